"""The recogniser with its BatchNorm statistics taken from people's drawings (AdaBN).

Usage::

    python benchmarks/recogniser_adabn.py --valid T05.npz T1.npz [--threads 2]

AdaBN (Li et al. 2016) adapts a network to a new domain by recomputing each BatchNorm
layer's mean and variance on that domain's inputs, the weights unchanged. The target
domain here is what people draw; the drawings it is computed on are the human drawings of
the recogniser's 240 *training* negative classes (``../shared/data/quickdraw-25``, already
training data), never a test drawing. Prints, before and after: top-1 on the teacher
validation samples of ``--valid``, top-1 on the 600 human test drawings of the 24 classes,
and the share of the held-out negative classes' drawings not recognised (at the shipped
temperature and threshold).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from recogniser_result import SHARED, human_test_drawings

from vinci_cli.creativity.recogniser import Recogniser, RecogniserNet, load_recogniser
from vinci_cli.creativity.recogniser_train import negative_split, read_classes
from vinci_cli.sketch.labelled import load_labelled


def report(rec: Recogniser, name: str, sets: dict[str, tuple[list, np.ndarray | None]]) -> None:
    k = len(rec.classes)
    parts = []
    for what, (sketches, truth) in sets.items():
        probs = rec.probabilities(sketches)
        if truth is None:
            rejected = np.mean([not v.recognized for v in rec.verdicts(probs, top=1)])
            parts.append(f"{what} not recognised {rejected:.1%}")
        else:
            parts.append(f"{what} top-1 {float((probs[:, :k].argmax(1) == truth).mean()):.1%}")
    print(f"{name}: " + "; ".join(parts))


@torch.no_grad()
def adapt_batchnorm(rec: Recogniser, sketches: list) -> None:
    """Replace every BatchNorm layer's running statistics by those of ``sketches``."""
    net = rec.net
    for layer in net.modules():
        if isinstance(layer, torch.nn.BatchNorm2d):
            layer.reset_running_stats()
            layer.momentum = None  # a plain average over every batch
    x = torch.from_numpy(rec.rasters(sketches))
    net.train()
    for a in range(0, len(x), 256):
        net.features(x[a:a + 256])
    net.eval()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--valid", nargs="+", required=True)
    ap.add_argument("--quickdraw", type=Path, default=SHARED / "data" / "quickdraw-25")
    ap.add_argument("--recogniser", type=Path, default=None,
                    help="a CNN recogniser folder (default: the embedded one, which must be a "
                    "CNN: v13 was, v14 is an ensemble)")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    rec = load_recogniser(args.recogniser)
    if not isinstance(rec.net, RecogniserNet):
        raise SystemExit("recogniser_adabn.py: --recogniser must be a CNN alone (its BatchNorm "
                         "layers are what it adapts); give a v13-like folder")
    classes = list(rec.classes)
    split = negative_split(args.quickdraw, classes)
    if list(split.held_out) != list(rec.metadata["held_out_negatives"]):
        raise SystemExit("the negative split differs from the recogniser's own")
    val: list = []
    truth_v: list[int] = []
    for f in args.valid:
        got = load_labelled(f)
        val += list(got.valid.sketches)
        truth_v += list(got.valid.labels)
    drawings, truth = human_test_drawings(args.quickdraw, classes)
    sets = {"teacher validation": (val, np.asarray(truth_v)),
            "human test drawings": (drawings, np.asarray(truth)),
            "held-out negatives": (read_classes(args.quickdraw, split.held_out), None)}
    report(rec, "shipped", sets)
    people = read_classes(args.quickdraw, split.train)
    adapt_batchnorm(rec, people)
    report(rec, f"AdaBN on the {len(people)} human training negatives", sets)


if __name__ == "__main__":
    main()
