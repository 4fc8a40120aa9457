"""The drawer's latent codes: where a trained VAE's decoder actually looks for z.

A Sketch-RNN VAE is trained with the KL term only down to its tolerance (eq. 5's
``max(KL, KL_min)``), so the posterior means of real drawings occupy a small region of z
(for the embedded drawer a per-dimension spread of about 0.1), while the prior N(0, I)
reaches far outside it: decoding prior draws gives scribbles the decoder never saw. The
standard remedy is *ex-post density estimation* (Ghosh et al. 2020, "From Variational to
Deterministic Autoencoders", sect. 4): after training, sample z from the distribution of
the encoder's posterior means of training drawings instead of from the prior. Here that
distribution is kept as it is, an empirical **bank** of posterior means ``mu(x)`` per class;
a blank-page drawing of class ``c`` decodes one code of ``c`` drawn uniformly.

The bank is part of a model folder (``latents.safetensors`` beside the weights), written
by ``vinci pretrain-latents`` (docs/pretrain.md); models without one sample the prior.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from numpy.typing import NDArray
from safetensors import SafetensorError
from safetensors.torch import load_file
from safetensors.torch import save as st_save

from vinci_cli.errors import ModelFormatError
from vinci_cli.fileio import write_bytes
from vinci_cli.model.pretrain_data import pad_batch
from vinci_cli.sketch.strokes import normalise

if TYPE_CHECKING:
    from vinci_cli.model.sketch_rnn import SketchRNN
    from vinci_cli.sketch.labelled import LabelledSet

LATENTS_FILE = "latents.safetensors"


@dataclass(frozen=True, eq=False)
class LatentBank:
    """Posterior means ``codes (N, z_size)`` (float32) and the class index of each
    (``labels (N,)``, or None for a model without classes)."""

    codes: NDArray[np.float32]
    labels: NDArray[np.int64] | None = None

    def __post_init__(self) -> None:
        if self.codes.ndim != 2 or len(self.codes) == 0:
            raise ValueError("a latent bank needs a non-empty (N, z_size) array of codes")
        if not np.isfinite(self.codes).all():
            raise ValueError("latent codes must be finite")
        if self.labels is not None and self.labels.shape != (len(self.codes),):
            raise ValueError("latent labels must have one class index per code")

    @property
    def z_size(self) -> int:
        return int(self.codes.shape[1])

    def of_class(self, index: int) -> LatentBank:
        """The codes of one class, without labels (a bound one-class model's bank)."""
        if self.labels is None:
            return self
        keep = self.labels == index
        if not keep.any():
            raise ValueError(f"the latent bank has no code of class {index}")
        return LatentBank(self.codes[keep])

    def pooled(self) -> LatentBank:
        """Every code, without labels (the mean-class model's bank)."""
        return LatentBank(self.codes)

    def pick(self, u: torch.Tensor, labels: torch.Tensor | None) -> torch.Tensor:
        """One code per row: row ``b`` takes code ``floor(u_b · n)`` of the ``n`` codes of
        its class ``labels[b]`` (of all codes without labels); ``u`` uniform in [0, 1)."""
        codes = torch.from_numpy(self.codes).to(u.device)
        if labels is None or self.labels is None:
            pools = [torch.arange(len(codes), device=u.device)] * len(u)
        else:
            own = torch.from_numpy(self.labels).to(u.device)
            pools = [torch.nonzero(own == int(c)).flatten() for c in labels]
        rows = []
        for b, pool in enumerate(pools):
            if len(pool) == 0:
                raise ValueError(f"the latent bank has no code of class {int(labels[b])}")
            rows.append(pool[min(int(u[b].item() * len(pool)), len(pool) - 1)])
        return codes[torch.stack(rows)]


@torch.no_grad()
def fit_latents(model: SketchRNN, sketches: Sequence[NDArray], labels: Sequence[int] | None,
                batch: int = 256) -> LatentBank:
    """The posterior means ``mu(x)`` of stroke-3 pixel ``sketches`` under ``model``'s
    encoder (eq. 2), with their class indices (required for a class-conditional model)."""
    cfg = model.config
    if model.encoder is None:
        raise ValueError("this Sketch-RNN has no encoder; it has no latent codes to fit")
    if cfg.classes and labels is None:
        raise ValueError("a class-conditional model needs the class of every drawing")
    if not len(sketches):
        raise ValueError("no drawings to fit latent codes on")
    was_training = model.training
    model.eval()
    out = []
    try:
        for a in range(0, len(sketches), batch):
            part = [normalise(s, cfg.scale_factor) for s in sketches[a:a + batch]]
            b = pad_batch(part, max(len(x) for x in part) + 1)
            enc = model.encode(torch.from_numpy(b.x5).to(model.device),
                               torch.from_numpy(b.lengths).to(model.device))
            out.append(enc.mu.float().cpu().numpy())
    finally:
        model.train(was_training)
    lab = None if not cfg.classes else np.asarray(labels, dtype=np.int64)
    return LatentBank(np.concatenate(out).astype(np.float32), lab)


def fit_from_labelled(model: SketchRNN, data: LabelledSet, per_class: int,
                      rng: np.random.Generator, split: str = "train") -> LatentBank:
    """A bank of ``per_class`` drawings of each class of the labelled set's ``split``
    (drawn without replacement; all of them when a class has fewer), matched to the
    model's classes by name."""
    classes = model.config.classes
    part = data.split(split)
    if classes:
        missing = sorted(set(classes) - set(data.classes))
        if missing:
            raise ValueError(f"the labelled set has no drawings of the model's classes "
                             f"{missing[:5]}")
        order = [data.classes.index(c) for c in classes]
    else:
        order = list(range(len(data.classes)))
    labels = np.asarray(part.labels)
    sketches, own = [], []
    for k, c in enumerate(order):
        idx = np.flatnonzero(labels == c)
        if not len(idx):
            raise ValueError(f"the {split} split has no drawing of class {data.classes[c]!r}")
        pick = np.sort(rng.choice(idx, min(per_class, len(idx)), replace=False))
        sketches += [part.sketches[int(i)] for i in pick]
        own += [k] * len(pick)
    return fit_latents(model, sketches, own if classes else None)


def save_latents(directory: str | Path, bank: LatentBank) -> Path:
    """Write ``latents.safetensors`` (float16 codes, int64 labels) atomically."""
    tensors = {"codes": torch.from_numpy(bank.codes).to(torch.float16)}
    if bank.labels is not None:
        tensors["labels"] = torch.from_numpy(bank.labels)
    path = Path(directory) / LATENTS_FILE
    write_bytes(path, st_save(tensors, metadata={"format": "vinci-latents"}))
    return path


def load_latents(directory: str | Path, z_size: int, n_classes: int) -> LatentBank | None:
    """The bank of a model folder, or None when it has none; ModelFormatError naming the
    file when it is unreadable or does not fit the model."""
    path = Path(directory) / LATENTS_FILE
    if not path.is_file():
        return None
    try:
        t = load_file(str(path))
    except (SafetensorError, OSError) as exc:
        raise ModelFormatError(f"{path}: unreadable latent codes ({exc})") from None
    if "codes" not in t:
        raise ModelFormatError(f"{path}: no 'codes' tensor")
    codes = t["codes"].to(torch.float32).numpy()
    labels = t["labels"].to(torch.int64).numpy() if "labels" in t else None
    if codes.ndim != 2 or codes.shape[1] != z_size:
        raise ModelFormatError(f"{path}: codes of shape {tuple(codes.shape)} do not fit "
                               f"z_size {z_size}")
    if n_classes and (labels is None or labels.shape != (len(codes),)
                      or set(labels.tolist()) != set(range(n_classes))):
        raise ModelFormatError(f"{path}: the codes need class labels covering every class "
                               f"0..{n_classes - 1}")
    try:
        return LatentBank(codes, labels if n_classes else None)
    except ValueError as exc:
        raise ModelFormatError(f"{path}: {exc}") from None
