"""Load on a local `vinci studio`: concurrent sessions asking Vinci to continue.

    python benchmarks/bench_studio.py [--sessions 20] [--turns 25] [--rows 30] \\
        [--guidance own 0] [--json OUT]

Starts a real server (uvicorn, a fresh database in a temp folder) in its own process, then
from one asyncio client opens ``--sessions`` sessions at once; each posts one stroke, then
asks for ``--turns`` continuations of ``--rows`` rows, one after another (the sessions run
concurrently). Prints p50/p95/max latency of the continuations, errors, throughput, and the
server's resident memory before and after. Every continuation is seeded (session, turn).
``--guidance`` runs the load once for each value on the same server, one after another:
``own`` sends no ``guidance`` (the model's own weight per class, the studio's default), a
number sends it (0 = plain sampling, which steps one decoder instead of two).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]


def _rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start(db: Path, port: int, threads: int) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": str(threads)}
    proc = subprocess.Popen([sys.executable, "-m", "vinci_cli", "studio", "--port", str(port),
                             "--db", str(db)], cwd=ROOT, env=env, stdout=subprocess.DEVNULL)
    for _ in range(600):
        try:
            if httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=1).status_code == 200:
                return proc
        except httpx.HTTPError:
            time.sleep(0.1)
    proc.kill()
    raise SystemExit("the studio did not start")


async def _session(client: httpx.AsyncClient, k: int, turns: int, rows: int,
                   lat: list[float], errors: list[str], guidance: float | None) -> None:
    r = await client.post("/api/sessions", json={"participant": f"bench-{k}"})
    sid = r.json()["id"]
    stroke = [[200 + 3 * k, 200, 0], [30, 0, 0], [0, 30, 0], [-30, 0, 1]]
    await client.post(f"/api/sessions/{sid}/strokes", json={"strokes": stroke})
    for t in range(turns):
        t0 = time.perf_counter()
        try:
            body: dict[str, float] = {"max_rows": rows, "seed": 1000 * k + t}
            if guidance is not None:
                body["guidance"] = guidance
            r = await client.post(f"/api/sessions/{sid}/continue", json=body)
            if r.status_code != 200:
                errors.append(f"{r.status_code} {r.text[:80]}")
                continue
        except httpx.HTTPError as exc:
            errors.append(type(exc).__name__)
            continue
        lat.append((time.perf_counter() - t0) * 1000)


async def _load(url: str, sessions: int, turns: int, rows: int, guidance: float | None = None
                ) -> tuple[list[float], list[str], float]:
    lat: list[float] = []
    errors: list[str] = []
    limits = httpx.Limits(max_connections=sessions)
    async with httpx.AsyncClient(base_url=url, timeout=300, limits=limits) as client:
        t0 = time.perf_counter()
        await asyncio.gather(*(_session(client, k, turns, rows, lat, errors, guidance)
                               for k in range(sessions)))
        return lat, errors, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sessions", type=int, default=20)
    ap.add_argument("--turns", type=int, default=25)
    ap.add_argument("--rows", type=int, default=30)
    ap.add_argument("--threads", type=int, default=1, help="torch threads of the server")
    ap.add_argument("--guidance", nargs="+", default=["own"],
                    help="'own' (no guidance field: the model's own weights) or weights W")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        port = _free_port()
        proc = _start(Path(tmp) / "studio.sqlite", port, args.threads)
        url = f"http://127.0.0.1:{port}"
        try:
            before = _rss_mib(proc.pid)
            # one warm-up continuation loads the model (not timed)
            asyncio.run(_load(url, 1, 1, 5))
            warm = _rss_mib(proc.pid)
            for g in args.guidance:
                w = None if g == "own" else float(g)
                lat, errors, wall = asyncio.run(_load(url, args.sessions, args.turns,
                                                      args.rows, w))
                runs.append((g, lat, errors, wall, _rss_mib(proc.pid)))
            health = httpx.get(f"{url}/api/health").json()
        finally:
            proc.send_signal(signal.SIGTERM)
            proc.wait(30)
    outs = [_summary(args, g, lat, errors, wall, before, warm, after, health)
            for g, lat, errors, wall, after in runs]
    print(json.dumps(outs[0] if len(outs) == 1 else outs, indent=2))
    if args.json:
        args.json.write_text(json.dumps(outs[0] if len(outs) == 1 else outs, indent=2) + "\n")


def _summary(args: argparse.Namespace, guidance: str, lat: list[float], errors: list[str],
             wall: float, before: float, warm: float, after: float,
             health: dict) -> dict[str, object]:
    """One load phase's figures."""
    q = (statistics.quantiles(lat, n=100, method="inclusive") if len(lat) > 1
         else [float("nan")] * 99)
    return {"guidance": guidance, "sessions": args.sessions, "turns": args.turns,
            "rows": args.rows, "continuations": len(lat), "errors": len(errors),
            "error_kinds": sorted(set(errors)), "p50_ms": round(q[49], 1),
            "p95_ms": round(q[94], 1), "max_ms": round(max(lat), 1) if lat else None,
            "per_s": round(len(lat) / wall, 1), "wall_s": round(wall, 1),
            "rss_start_mib": round(before, 1), "rss_model_loaded_mib": round(warm, 1),
            "rss_after_mib": round(after, 1), "health_after": health,
            "cpus": os.cpu_count()}


if __name__ == "__main__":
    main()
