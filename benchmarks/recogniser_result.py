"""The recogniser (and the likelihood bank) on human Quick, Draw! drawings.

    python benchmarks/recogniser_result.py [--recogniser DIR] [--quickdraw DIR]
        [--bank DIR | --no-bank] [--out docs/img/recogniser-confusion.png] [--threads 1]

(a) the 25 human drawings of each of the 24 model classes (the test set: never trained or
validated on): top-1 over the 24 classes (argmax with "none" left out), the share
*recognised* (as any class) and the share recognised as the right class;
(b) the human drawings of the 60 negative classes the recogniser's config names as held out:
the share called "none" or below the threshold (not recognised); (c) the 24×24 confusion
matrix of the top-1 (rows: true class), plus a column counting each row's drawings whose
verdict is "none", as a PNG; (d) the likelihood bank (one Sketch-RNN per class, lowest
per-step NLL, :class:`vinci_cli.creativity.bank.ClassBank`) on the same drawings; (e) 200
random 40-row pen-down scribbles (``N(0, 25²)`` offsets): the share recognised; (f) with
the bank, the two together as a product of experts (top-1 of ``log p_rec + α log p_bank``
for a few α). Prints a markdown table.
"""

from __future__ import annotations

import argparse
import io
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
if not SHARED.is_dir():
    SHARED = Path("/work/shared")


def confusion_png(confusion: np.ndarray, rows: list[str], cols: list[str], title: str,
                  path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vinci_cli.fileio import write_bytes

    fig, ax = plt.subplots(figsize=(10, 8.5))
    im = ax.imshow(confusion, cmap="Blues", vmin=0,
                   vmax=max(1, int(confusion[:, :len(rows)].sum(1).max())))
    ax.set_xticks(range(len(cols)), cols, rotation=90, fontsize=8)
    ax.set_yticks(range(len(rows)), rows, fontsize=8)
    ax.set_xlabel("recogniser's top class among the 24")
    ax.set_ylabel("what the person drew (25 Quick, Draw! drawings each)")
    for i in range(confusion.shape[0]):
        for j in range(confusion.shape[1]):
            if confusion[i, j]:
                colour = "white" if confusion[i, j] > confusion.max() / 2 else "black"
                ax.text(j, i, str(confusion[i, j]), ha="center", va="center", fontsize=6,
                        color=colour)
    ax.axvline(len(rows) - 0.5, color="grey", lw=0.8)
    ax.set_title(title, fontsize=10)
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    write_bytes(path, buf.getvalue())


def human_test_drawings(quickdraw: Path, classes: list[str]) -> tuple[list, list[int]]:
    """The human drawings of ``classes`` in ``quickdraw`` (the test set) and their class
    indices."""
    from vinci_cli.creativity.recogniser_train import quickdraw_name, read_classes

    drawings, truth = [], []
    for i, c in enumerate(classes):
        got = read_classes(quickdraw, [quickdraw_name(c)])
        drawings += got
        truth += [i] * len(got)
    return drawings, truth


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recogniser", type=Path, default=None,
                    help="recogniser folder (default: the embedded one)")
    ap.add_argument("--quickdraw", type=Path, default=SHARED / "data" / "quickdraw-25")
    ap.add_argument("--bank", type=Path, default=SHARED / "models" / "sketch-rnn-js")
    ap.add_argument("--no-bank", action="store_true", help="skip the likelihood bank")
    ap.add_argument("--bank-negatives", type=int, default=10,
                    help="held-out drawings per class the bank scores (it takes ~0.26 s a "
                         "drawing on one core; 25 = all)")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "img" /
                    "recogniser-confusion.png")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from vinci_cli.creativity.recogniser import NONE, load_recogniser
    from vinci_cli.creativity.recogniser_train import read_classes

    rec = load_recogniser(args.recogniser)
    classes = list(rec.classes)
    k = len(classes)
    pos, truth = human_test_drawings(args.quickdraw, classes)
    truth_a = np.array(truth)
    held = list(rec.metadata.get("held_out_negatives", []))
    neg = read_classes(args.quickdraw, held)

    t0 = time.perf_counter()
    p_pos = rec.probabilities(pos)
    p_neg = rec.probabilities(neg)
    t_rec = time.perf_counter() - t0
    top1 = p_pos[:, :k].argmax(axis=1)
    v_pos = rec.verdicts(p_pos, top=1)
    v_neg = rec.verdicts(p_neg, top=1)
    r = {
        "top1": float((top1 == truth_a).mean()),
        "recognised": float(np.mean([v.recognized for v in v_pos])),
        "recognised_right": float(np.mean([v.recognized and v.label == classes[t]
                                           for v, t in zip(v_pos, truth, strict=True)])),
        "neg_rejected": float(np.mean([not v.recognized for v in v_neg])),
        "neg_none": float(np.mean([v.label == NONE for v in v_neg])),
    }
    # an RL agent's cheapest ink: 40 pen-down rows of N(0, 25²) offsets, 200 seeds
    scribbles = []
    for seed in range(200):
        rows = np.zeros((40, 3), np.float32)
        rows[:, :2] = np.random.default_rng(seed).normal(0, 25, (40, 2))
        scribbles.append(rows)
    r["scribbles_recognised"] = float(np.mean([v.recognized for v in rec.verdicts(
        rec.probabilities(scribbles), top=1)]))
    confusion = np.zeros((k, k + 1), dtype=int)
    for t, p, v in zip(truth, top1, v_pos, strict=True):
        confusion[t, p] += 1
        confusion[t, k] += v.label == NONE
    r["humans_none"] = float(confusion[:, k].sum() / len(pos))
    confusion_png(
        confusion, classes, [*classes, "(called none)"],
        f"Recogniser on human drawings: top-1 {r['top1']:.1%} over the 24 classes ('none' "
        f"left out);\nlast column: how many of the row's drawings its verdict calls 'none'",
        args.out)

    b: dict[str, float] | None = None
    t_bank = 0.0
    if not args.no_bank and args.bank.is_dir():
        from vinci_cli.creativity.bank import ClassBank

        bank = ClassBank.load(args.bank)
        order = [bank.index(c) for c in classes]
        t0 = time.perf_counter()
        c_pos = bank.classify(pos)
        per = max(1, args.bank_negatives)
        neg_b = [s for name in held
                 for s in read_classes(args.quickdraw, [name])[:per]]
        c_neg = bank.classify(neg_b)
        t_bank = time.perf_counter() - t0
        n_bank_neg = len(neg_b)
        b = {
            "top1": float(np.mean([order.index(c.index) == t
                                   for c, t in zip(c_pos, truth, strict=True)])),
            "recognised": float(np.mean([c.recognised for c in c_pos])),
            "recognised_right": float(np.mean([c.recognised and order.index(c.index) == t
                                               for c, t in zip(c_pos, truth, strict=True)])),
            "neg_rejected": float(np.mean([not c.recognised for c in c_neg])),
        }
        # the two judges together (a product of experts): top-1 of log p_rec + α log p_bank
        # over the 24 classes, p_bank = softmax(−β · nll) at the bank's β
        from vinci_cli.creativity.bank import probabilities as bank_probs

        nll = np.array([c.nll for c in c_pos], dtype=np.float64)[:, order]
        log_b = np.log(np.clip(bank_probs(np.where(np.isfinite(nll), nll, 1e4).T,
                                          bank.config.beta).T, 1e-300, 1.0))
        q = p_pos[:, :k] / p_pos[:, :k].sum(axis=1, keepdims=True)
        log_r = np.log(np.clip(q, 1e-300, 1.0))
        ensemble = {a: float(((log_r + a * log_b).argmax(axis=1) == truth_a).mean())
                    for a in (0.0, 0.1, 0.25, 0.5, 1.0, 2.0)}

    def cell(d: dict[str, float] | None, key: str) -> str:
        return "—" if d is None or key not in d else f"{d[key]:.1%}"

    print(f"{len(pos)} human drawings of {k} classes; {len(neg)} of {len(held)} held-out "
          f"negative classes; recogniser {t_rec:.1f} s (T = {rec.temperature:.3f}, "
          f"threshold {rec.threshold:.2f})")
    if b is not None:
        print(f"likelihood bank ({args.bank}, lowest per-step NLL, margin >= "
              f"{bank.config.min_margin}): the {len(pos)} drawings and {n_bank_neg} held-out "
              f"drawings (the first {per} of each class), {t_bank:.0f} s")
    print()
    print("| measure | recogniser | likelihood bank |")
    print("| --- | --- | --- |")
    rows = [("top-1 on the human drawings of the 24 classes", "top1"),
            ("recognised (any class)", "recognised"),
            ("recognised as the right class", "recognised_right"),
            ("human drawings of the classes called 'none'", "humans_none"),
            ("held-out negatives not recognised (none or below threshold)", "neg_rejected"),
            ("held-out negatives called 'none'", "neg_none"),
            ("random 40-row scribbles recognised (200)", "scribbles_recognised")]
    for label, key in rows:
        print(f"| {label} | {cell(r, key)} | {cell(b, key)} |")
    if b is not None:
        print()
        print("recogniser × bank, top-1 of log p_recogniser + α · log p_bank over the 24 "
              "classes: " + ", ".join(f"α {a:g} {t:.1%}" for a, t in ensemble.items()))
    print()
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
