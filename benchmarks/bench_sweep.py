"""`vinci sweep` against the same trials run one after the other (docs/benchmarks.md).

Two trials (seeds 0 and 1) of ``--episodes`` black-pixels episodes, one torch thread each:
first trained back to back with ``trainer.train`` in this process, then as one sweep on local
Ray with ``--cpus-per-trial 1`` (Ray's start-up and shutdown included in its time). Checks
that the sweep's trials reproduce the sequential runs exactly and prints both wall times.

    nice -n 5 python benchmarks/bench_sweep.py [--episodes 10] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from vinci_cli.rl.config import flag_layer
from vinci_cli.rl.sweep import SweepSpec, plan
from vinci_cli.rl.sweep_run import run_sweep
from vinci_cli.rl.trainer import train


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seeds", type=int, default=2, help="trials (one per seed)")
    ap.add_argument("--max-strokes", type=int, default=None)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    layer = flag_layer({"env": {"reward": "black-pixels", "max_strokes": args.max_strokes},
                        "train": {"episodes": args.episodes, "device": "cpu"}})
    spec = SweepSpec((layer,), tuple(range(args.seeds)), cpus_per_trial=1)
    trials = plan(spec)
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        t0 = time.perf_counter()
        runs = {t.name: train(t.config, Path(tmp) / "seq" / t.name) for t in trials}
        seq_s = time.perf_counter() - t0
        sequential = {n: s.final_reward for n, s in runs.items()}
        t0 = time.perf_counter()
        result = run_sweep(spec, Path(tmp) / "sweep")
        sweep_s = time.perf_counter() - t0
        swept = {r.name: r.summary.get("final_reward") for r in result.rows}
        trial_s = {"sequential": [round(s.wall_s, 1) for s in runs.values()],
                   "sweep": [round(float(r.summary.get("wall_s") or 0), 1)
                             for r in result.rows]}
    same = all(abs(sequential[n] - swept[n]) < 1e-6 for n in sequential)
    out = {"trials": len(trials), "episodes": args.episodes,
           "max_strokes": trials[0].config.env.max_strokes,
           "sequential_s": round(seq_s, 1), "sweep_s": round(sweep_s, 1),
           "ratio": round(sweep_s / seq_s, 2), "same_results": same,
           "trial_train_s": trial_s}
    print(json.dumps(out))
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
