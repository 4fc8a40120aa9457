"""What the recogniser calls random jagged walks (docs/pretrain.md, "Lantern: the teacher's
unfinished drawings"): is its "lantern" any jagged line, or the lantern teacher's own kind?

Usage::

    python benchmarks/recogniser_walks.py [--n 64] [--rows 60] [--seed 0] [--recogniser DIR]

Each walk is ``--rows`` offsets drawn from a Gaussian drifting down and to the right (mean
(4, 3) px, σ 6 px), the pen lifted at 5 % of the rows: a line as jagged as the lantern
teacher's, with none of its habits. Prints the verdicts' counts ("none" when not recognised).
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

import numpy as np

from vinci_cli.creativity.recogniser import load_recogniser


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=64)
    ap.add_argument("--rows", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--recogniser", type=Path, default=None)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    walks = []
    for _ in range(args.n):
        offsets = rng.normal([4.0, 3.0], [6.0, 6.0], size=(args.rows, 2))
        pen = (rng.random((args.rows, 1)) < 0.05).astype(np.float64)
        pen[-1] = 1.0
        walks.append(np.hstack([offsets, pen]).astype(np.float32))
    verdicts = load_recogniser(args.recogniser).classify(walks)
    counts = Counter(v.label if v.recognized else "none" for v in verdicts)
    print(", ".join(f"{label} {n}" for label, n in counts.most_common()), f"(of {args.n})")


if __name__ == "__main__":
    main()
