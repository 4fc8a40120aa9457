"""The drawer's own class likelihood as a judge of people's drawings, alone and beside the
recogniser.

Usage::

    python benchmarks/drawer_as_judge.py --valid T05.npz T1.npz [--threads 2]

The embedded class-conditional drawer scores each of the 600 human test drawings of its 24
classes (``../shared/data/quickdraw-25``) under every class; the class of the lowest
per-step NLL (``vinci score``'s) is its verdict:

- at z = 0, as :func:`vinci_cli.model.classes.fit_labels` reads a seed (the class ``vinci
  draw --seed-shape`` continues as when none is asked for);
- at z = the encoder's mean for the drawing: the encoder does not see the class, so the KL
  term of the ELBO is the same for every class and the ELBO's argmax is this one.

Then the recogniser and the drawer together, ``log p_rec(c) − λ · nll_c`` over the 24
classes, with λ **chosen on the validation samples of ``--valid``** (teacher samples drawn
for this, never trained on: ``vinci pretrain-data --per-class 1 --valid-per-class 50
--seed S``), the best of a grid, ties to the smaller; the test drawings are scored once, at
that λ. The test drawings choose nothing.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch
from drawer_result import bind_latent
from recogniser_result import SHARED, human_test_drawings

from vinci_cli.creativity.recogniser import load_recogniser
from vinci_cli.model.classes import bind_class, class_fits
from vinci_cli.model.pretrain_data import pad_batch
from vinci_cli.model.scoring import sketch_nll
from vinci_cli.model.store import load_model
from vinci_cli.sketch.labelled import load_labelled
from vinci_cli.sketch.strokes import as_stroke3

GRID = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0)


@torch.no_grad()
def encoder_mean_nll(model, sketches: list[np.ndarray]) -> np.ndarray:
    """``(n, C)``: each sketch's per-step NLL under each class at z = its encoder mean."""
    bound = [bind_class(model, k) for k in range(len(model.config.classes))]
    s = model.config.scale_factor
    out = np.zeros((len(sketches), len(bound)))
    for i, sk in enumerate(sketches):
        sk = np.asarray(as_stroke3(np.asarray(sk)), dtype=np.float32)
        norm = sk.copy()
        norm[:, :2] /= s
        b = pad_batch([norm], len(norm) + 1)
        mu, _ = model.encode(torch.from_numpy(b.x5), torch.from_numpy(b.lengths))
        out[i] = sketch_nll([bind_latent(m, mu[0]) for m in bound], [sk])[:, 0]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--valid", nargs="+", required=True, help="labelled .npz files whose "
                    "validation split chooses λ")
    ap.add_argument("--quickdraw", type=Path, default=SHARED / "data" / "quickdraw-25")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    model = load_model("default")
    model.eval()
    rec = load_recogniser(None)
    classes = list(model.config.classes)
    if classes != list(rec.classes):
        raise SystemExit("the drawer's and the recogniser's classes differ")
    k = len(classes)

    val: list[np.ndarray] = []
    truth_v: list[int] = []
    for f in args.valid:
        got = load_labelled(f)
        if list(got.classes) != classes:
            raise SystemExit(f"{f}: not the drawer's classes")
        val += list(got.valid.sketches)
        truth_v += list(got.valid.labels)
    tv = np.asarray(truth_v)
    t0 = time.perf_counter()
    nll_v = encoder_mean_nll(model, val)
    log_v = np.log(rec.probabilities(val)[:, :k] + 1e-12)
    acc = {lam: float(((log_v - lam * nll_v).argmax(1) == tv).mean()) for lam in GRID}
    chosen = max(GRID, key=lambda lam: (acc[lam], -lam))
    print(f"validation ({len(val)} teacher samples, {time.perf_counter() - t0:.0f} s): "
          f"drawer alone {float(((-nll_v).argmax(1) == tv).mean()):.1%}; recogniser × "
          "drawer by λ: " + ", ".join(f"{lam:g} {a:.1%}" for lam, a in acc.items())
          + f"; chosen λ = {chosen:g}")

    drawings, truth = human_test_drawings(args.quickdraw, classes)
    tt = np.asarray(truth)
    t0 = time.perf_counter()
    fit0 = class_fits(model, [np.asarray(d) for d in drawings])
    t_fit0 = time.perf_counter() - t0
    t0 = time.perf_counter()
    nll_t = encoder_mean_nll(model, drawings)
    t_mu = time.perf_counter() - t0
    log_t = np.log(rec.probabilities(drawings)[:, :k] + 1e-12)
    print(f"the {len(drawings)} human test drawings: top-1 of the drawer's class fit at z = 0 "
          f"{float((fit0.argmax(1) == tt).mean()):.1%} ({t_fit0:.0f} s), at z = the encoder "
          f"mean {float(((-nll_t).argmax(1) == tt).mean()):.1%} ({t_mu:.0f} s); the "
          f"recogniser alone {float((log_t.argmax(1) == tt).mean()):.1%}; recogniser × drawer "
          f"at the chosen λ {chosen:g}: "
          f"{float(((log_t - chosen * nll_t).argmax(1) == tt).mean()):.1%}")


if __name__ == "__main__":
    main()
