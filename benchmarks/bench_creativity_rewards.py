"""Per-call cost of the creativity rewards as the environment calls them (once per step).

Each reward is called on the growing prefix of one drawing (the circle seed, then a Sketch-RNN
continuation), as in an episode: the incremental path feeds one new row per call. Side by side
in the same run, the same calls with ``reset()`` before each one (every call re-reads the
whole prefix: what a reward without the prefix cache would pay). Also the cost of building
each reward (judge loading, reference norms, the ``torrance`` population).

``--judge bank`` (the default here) judges with the class bank ``--bank``; ``--judge
recogniser`` with the embedded raster recogniser (no bank), which rasterises the whole
sketch at every call: no prefix cache, so "fresh" costs what "incremental" does, except for
the reference model's part.

    python benchmarks/bench_creativity_rewards.py [--judge bank|recogniser] [--bank DIR]
        [--reference MODEL] [--steps 100] [--threads 1]

``--reference default`` measures the rewards as ``vinci train --reward creative`` runs them
with no options (the embedded drawer, a 24-class mixture, is the reference).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "models" / "sketch-rnn-js"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--judge", choices=("bank", "recogniser"), default="bank")
    ap.add_argument("--bank", default=str(SHARED), help="class models (folder or NAME,NAME); "
                    "--judge bank only")
    ap.add_argument("--reference", default=str(SHARED / "sheep.gen.json"))
    ap.add_argument("--steps", type=int, default=100, help="rows after the seed")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--fresh-every", type=int, default=10,
                    help="time the no-cache path on every k-th prefix (it is slow)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from vinci_cli.model import store
    from vinci_cli.model.classes import choose_labels, has_classes
    from vinci_cli.model.sampling import sample
    from vinci_cli.rewards import Sketch, load_reward
    from vinci_cli.sketch.shapes import seed_shape
    from vinci_cli.sketch.strokes import as_stroke3

    seed = seed_shape("circle")
    ref = store.load_model(args.reference)
    # A class-conditional reference (`default`) continues the seed as its best-fitting
    # class; it often stops at once, so the longest of 4 drawings is the one timed.
    k = 4 if has_classes(ref) else 1
    labels = choose_labels(ref, as_stroke3(seed), k, np.random.default_rng(0)) if k > 1 else None
    drawing = max(sample(ref, k, seed_strokes=seed, temperature=0.5, max_len=args.steps,
                         labels=labels, generator=torch.Generator().manual_seed(0)), key=len)
    n = len(seed)
    prefixes = [drawing[:k] for k in range(n + 1, len(drawing) + 1)]
    sketches = [Sketch.from_strokes(p, n_seed=n) for p in prefixes]
    common = {"bank": args.bank} if args.judge == "bank" else {"judge": "recogniser"}
    specs = {
        "recognizable": {**common, "target": "sheep"},
        "novelty": {**common, "reference": args.reference},
        "creative": {**common, "reference": args.reference},
        "torrance": {**common, "reference": args.reference, "item": "repeated-circles"},
    }
    judge = f"bank {args.bank}" if args.judge == "bank" else "the embedded recogniser"
    print(f"judge: {judge}; reference {args.reference}; torch threads {args.threads}; "
          f"{len(prefixes)} calls on prefixes of {n + 1}..{len(drawing)} rows")
    print(f"{'reward':13} {'build s':>8} {'ms/call inc':>12} {'ms/call fresh':>14} "
          f"{'ratio':>6}")
    for name, opts in specs.items():
        t0 = time.perf_counter()
        reward = load_reward(name, opts)
        build = time.perf_counter() - t0
        reward.reset()
        t0 = time.perf_counter()
        inc = [reward(s) for s in sketches]
        per_inc = (time.perf_counter() - t0) / len(sketches) * 1e3
        picks = sketches[:: args.fresh_every]
        t0 = time.perf_counter()
        fresh = []
        for s in picks:
            reward.reset()
            fresh.append(reward(s))
        per_fresh = (time.perf_counter() - t0) / len(picks) * 1e3
        assert np.allclose(fresh, inc[:: args.fresh_every], atol=1e-5), name
        print(f"{name:13} {build:8.2f} {per_inc:12.2f} {per_fresh:14.2f} "
              f"{per_fresh / per_inc:6.1f}")


if __name__ == "__main__":
    main()
