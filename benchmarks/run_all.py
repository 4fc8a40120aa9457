"""Every speed benchmark once, at a size that finishes in a few minutes (``make bench``).

    python benchmarks/run_all.py [--only NAME ...] [--list]

Each benchmark runs in its own process, one after the other (never two at once: this
machine has two cores), with one torch thread, and prints its own side-by-side table.
The figures in docs/benchmarks.md were measured with each script's own, larger settings
(the command is beside each figure); this runner is the smoke run that keeps them working.
Exit status 1 when any benchmark fails, naming it.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

# name -> arguments: small sizes, so the whole run stays within a few minutes
BENCHMARKS: dict[str, list[str]] = {
    "bench_ddpg": ["--threads", "1", "--reps", "5"],
    "bench_env": ["--episodes", "20", "--encoder-episodes", "1", "--threads", "1"],
    "bench_render": ["--repeat", "2"],
    "bench_pretrain": ["--steps", "2", "--threads", "1"],
    "bench_studio": ["--sessions", "4", "--turns", "3", "--rows", "10"],
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", choices=sorted(BENCHMARKS), help="run only these")
    ap.add_argument("--list", action="store_true", help="list the benchmarks and exit")
    args = ap.parse_args()
    if args.list:
        for name, extra in BENCHMARKS.items():
            print(name, " ".join(extra))
        return 0
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    failed = []
    for name in args.only or BENCHMARKS:
        cmd = [sys.executable, str(HERE / f"{name}.py"), *BENCHMARKS[name]]
        print(f"== {name}: {' '.join(cmd[1:])}", flush=True)
        t0 = time.perf_counter()
        rc = subprocess.call(cmd, env=env)
        print(f"== {name}: exit {rc} in {time.perf_counter() - t0:.1f} s", flush=True)
        if rc != 0:
            failed.append(name)
    if failed:
        print(f"error: benchmark(s) failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
