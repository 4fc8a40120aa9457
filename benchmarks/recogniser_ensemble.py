"""Averaging several recognisers (docs/recogniser.md): top-1 over the 24 classes on the 600
human test drawings of ``quickdraw-25`` for each recogniser alone, and for the mean of their
calibrated probabilities and of their log-probabilities.

    python benchmarks/recogniser_ensemble.py runs/recog-v8 runs/recog-v9 [--threads 2]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

SHARED = Path(__file__).resolve().parents[2] / "shared"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recognisers", nargs="+", type=Path)
    ap.add_argument("--quickdraw", type=Path, default=SHARED / "data" / "quickdraw-25")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from recogniser_result import human_test_drawings

    from vinci_cli.creativity.recogniser import load_recogniser, log_softmax_t

    recs = [load_recogniser(p) for p in args.recognisers]
    classes = list(recs[0].classes)
    if any(list(r.classes) != classes for r in recs):
        raise SystemExit("the recognisers must have the same classes")
    k = len(classes)
    drawings, truth = human_test_drawings(args.quickdraw, classes)
    t = np.array(truth)
    logp = [np.asarray(log_softmax_t(r.logits(drawings), r.temperature, k)) for r in recs]
    for path, lp in zip(args.recognisers, logp, strict=True):
        print(f"{path}: top-1 {np.mean(lp[:, :k].argmax(1) == t):.1%}")
    mean_p = np.mean([np.exp(lp) for lp in logp], axis=0)
    print(f"mean of probabilities: top-1 {np.mean(mean_p[:, :k].argmax(1) == t):.1%}")
    mean_lp = np.mean(logp, axis=0)
    print(f"mean of log-probabilities: top-1 {np.mean(mean_lp[:, :k].argmax(1) == t):.1%}")


if __name__ == "__main__":
    main()
