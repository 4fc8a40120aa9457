"""Classification by lowest NLL: each model's own samples, scored under every model.

    python benchmarks/classify_confusion.py [--per-class 10] [--out runs/classify_confusion.png]

Samples ``--per-class`` sketches from each shared sketch-rnn-js model (batched, τ = 0.5,
seeded), scores every sample under all models with :class:`vinci_cli.model.scoring.ScoringBank`
and assigns it the class of the lowest per-step NLL. Prints the accuracy, a per-class table
and the confusion matrix (markdown), and writes the confusion heatmap as a PNG.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from vinci_cli.model.sampling import sample
from vinci_cli.model.scoring import ScoringBank
from vinci_cli.model.sketch_rnn_js import read_gen_json

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_MODELS = ROOT.parent / "shared" / "models" / "sketch-rnn-js"
DEFAULT_OUT = ROOT / "runs" / "classify_confusion.png"


def heatmap(confusion: np.ndarray, names: list[str], accuracy: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vinci_cli.fileio import write_bytes

    fig, ax = plt.subplots(figsize=(9, 8))
    im = ax.imshow(confusion, cmap="Blues", vmin=0, vmax=confusion.sum(axis=1).max())
    ax.set_xticks(range(len(names)), names, rotation=90, fontsize=8)
    ax.set_yticks(range(len(names)), names, fontsize=8)
    ax.set_xlabel("class by lowest NLL")
    ax.set_ylabel("model that drew the sketch")
    for i in range(len(names)):
        for j in range(len(names)):
            if confusion[i, j]:
                colour = "white" if confusion[i, j] > confusion.max() / 2 else "black"
                ax.text(
                    j, i, str(confusion[i, j]), ha="center", va="center", fontsize=6, color=colour
                )
    ax.set_title(f"Sketch-RNN samples classified by lowest NLL: accuracy {accuracy:.1%}")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    write_bytes(path, buf.getvalue())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", type=Path, default=DEFAULT_MODELS)
    parser.add_argument("--per-class", type=int, default=10)
    parser.add_argument("--temperature", type=float, default=0.5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--float64", action="store_true", help="score in float64 (slower)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args()
    files = sorted(args.models.glob("*.gen.json"))
    models = [read_gen_json(f) for f in files]
    names = [str(m.metadata.get("name")) for m in models]
    t0 = time.perf_counter()
    sketches, truth = [], []
    for i, m in enumerate(models):
        gen = torch.Generator().manual_seed(args.seed * 1000 + i)
        sketches += sample(m, args.per_class, temperature=args.temperature, generator=gen)
        truth += [i] * args.per_class
    t_sample = time.perf_counter() - t0
    bank = ScoringBank(models, dtype=torch.float64 if args.float64 else torch.float32)
    t0 = time.perf_counter()
    nll = bank.nll(sketches)
    t_score = time.perf_counter() - t0
    pred = nll.argmin(axis=0)
    truth_a = np.array(truth)
    k = len(models)
    confusion = np.zeros((k, k), dtype=int)
    for t, p in zip(truth_a, pred, strict=True):
        confusion[t, p] += 1
    accuracy = float((pred == truth_a).mean())
    print(
        f"{len(sketches)} samples ({args.per_class} per class, tau={args.temperature}, "
        f"seed {args.seed}); sampling {t_sample:.1f} s, scoring under {k} models "
        f"{t_score:.1f} s ({t_score / len(sketches) * 1e3:.0f} ms per sketch, "
        f"{'float64' if args.float64 else 'float32'})"
    )
    print(f"accuracy (own class has the lowest nll): {accuracy:.1%}")
    ranks = [int(np.argsort(nll[:, j]).tolist().index(t)) for j, t in enumerate(truth)]
    print(f"top-3 accuracy: {np.mean(np.array(ranks) < 3):.1%}")
    print()
    print("| class | own class | most often taken for |")
    print("| --- | --- | --- |")
    for i, name in enumerate(names):
        row = confusion[i].copy()
        row[i] = 0
        other = f"{names[int(row.argmax())]} ({row.max()})" if row.max() else "-"
        print(f"| {name} | {confusion[i, i]}/{confusion[i].sum()} | {other} |")
    print()
    print("| drawn by \\ taken for | " + " | ".join(str(i + 1) for i in range(k)) + " |")
    print("| --- " * (k + 1) + "|")
    for i, name in enumerate(names):
        cells = [str(c) if c else "." for c in confusion[i]]
        print(f"| {i + 1} {name} | " + " | ".join(cells) + " |")
    heatmap(confusion, names, accuracy, args.out)
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
