"""A pre-training run's record: ``metrics.csv`` and the loss curves ``loss.png``."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

from vinci_cli import fileio

METRIC_FIELDS = (
    "step",
    "epoch",
    "split",
    "loss",
    "recon",
    "kl",
    "offset",
    "pen",
    "nll",
    "lr",
    "kl_weight",
    "wall_s",
)


def write_metrics(path: Path, rows: list[dict[str, Any]]) -> None:
    """The metric rows as CSV, atomically."""
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=METRIC_FIELDS, extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in METRIC_FIELDS})
    fileio.write_text(path, out.getvalue())


def plot_curves(path: Path, rows: list[dict[str, Any]]) -> None:
    """Loss curves (train loss/recon, validation recon and NLL) as a PNG, atomically."""
    import matplotlib  # heavy and only needed for the PNG: imported when plotting

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 4.5), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
    train = [r for r in rows if r["split"] == "train"]
    valid = [r for r in rows if r["split"] == "valid"]
    if train:
        ax.plot([r["step"] for r in train], [r["loss"] for r in train], lw=1, label="train loss")
        ax.plot(
            [r["step"] for r in train], [r["recon"] for r in train], lw=1, label="train recon $L_R$"
        )
    if valid:
        ax.plot(
            [r["step"] for r in valid],
            [r["recon"] for r in valid],
            "o-",
            ms=3,
            label="valid recon $L_R$",
        )
        if any(r.get("nll") is not None for r in valid):
            ax2 = ax.twinx()
            ax2.plot(
                [r["step"] for r in valid],
                [r.get("nll") for r in valid],
                "s--",
                ms=3,
                color="tab:red",
                label="valid NLL / step (pixels)",
            )
            ax2.set_ylabel("valid NLL per step (pixel units)")
            ax2.legend(loc="upper center", fontsize=8)
    ax.set_xlabel("step")
    ax.set_ylabel("loss (model units)")
    ax.set_title("Sketch-RNN pre-training")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    fileio.write_bytes(path, buf.getvalue())
