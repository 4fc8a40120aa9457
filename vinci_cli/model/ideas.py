"""The drawer's ideas: which class a class-conditional drawer draws from a given start.

Continuing a seed with no class asked for, the drawer has to choose what the seed becomes.
Without a learnt choice it takes the class that fits the seed best
(:func:`~vinci_cli.model.classes.fit_labels`), the same class for every response; on a
blank page a class drawn uniformly. An :class:`IdeaPolicy` is a learnt distribution over the
classes given the start, ``π(c | s) = softmax_c(logits)`` with

    f_c(s) = −NLL_c(s)          the seed's per-step log-likelihood under class c (``vinci
                                score``; 0 for every class on a blank page;
                                :func:`~vinci_cli.model.classes.class_fits`)
    logits_c = f_c + b_c + Σ_k W_ck · (f_k − mean_j f_j)

At ``b = 0, W = 0`` it is the *fit prior* ``π_0(c | s) = softmax(f)``: the classes ranked as
``fit_labels`` ranks them (its mode is the best fit), uniform on a blank page; ``W = (k −
1)·I`` makes it ``softmax(k·f)``, a sharper prior with the same ranking. ``b`` learns
which ideas pay from anywhere, ``W`` which pay given how the seed fits each class.
``vinci finetune --learn ideas`` trains it on a reward with the drawer frozen
(:mod:`vinci_cli.rl.finetune`); it is kept in a model folder beside the weights
(``ideas.safetensors``) and used wherever a class is chosen for the drawer
(:func:`~vinci_cli.model.classes.choose_labels`): ``vinci draw`` without ``--class`` and the
Torrance battery's model subjects.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from numpy.typing import NDArray
from safetensors import SafetensorError
from safetensors.torch import load_file
from safetensors.torch import save as st_save
from torch import Tensor

from vinci_cli.errors import ModelFormatError
from vinci_cli.fileio import write_bytes

IDEAS_FILE = "ideas.safetensors"


@dataclass(frozen=True, eq=False)
class IdeaPolicy:
    """The learnt part of ``π(c | s)``: class biases ``bias (C,)`` and the fit-to-class map
    ``weight (C, C)`` (float32)."""

    bias: NDArray[np.float32]
    weight: NDArray[np.float32]

    def __post_init__(self) -> None:
        c = self.bias.shape
        if len(c) != 1 or c[0] < 1 or self.weight.shape != (c[0], c[0]):
            raise ValueError("an idea policy needs bias (C,) and weight (C, C)")
        if not (np.isfinite(self.bias).all() and np.isfinite(self.weight).all()):
            raise ValueError("an idea policy's weights must be finite")

    @classmethod
    def fit_prior(cls, n_classes: int, sharpness: float = 1.0) -> IdeaPolicy:
        """The fit prior ``softmax(k·f)``: ``b = 0, W = (k − 1)·I`` (``f + (k − 1)(f − mean
        f)`` is ``k·f`` up to a constant); ``k = 1``, ``W = 0``, is ``softmax(f)``."""
        return cls(np.zeros(n_classes, np.float32),
                   ((sharpness - 1.0) * np.eye(n_classes)).astype(np.float32))

    @property
    def n_classes(self) -> int:
        return int(self.bias.shape[0])


def idea_logits(features: Tensor, bias: Tensor, weight: Tensor) -> Tensor:
    """``logits_c = f_c + b_c + Σ_k W_ck (f_k − mean f)`` for features ``(n, C)``
    (differentiable in ``bias`` and ``weight``)."""
    centred = features - features.mean(-1, keepdim=True)
    return features + bias + centred @ weight.T


def idea_probs(policy: IdeaPolicy, features: NDArray[np.float64]) -> NDArray[np.float64]:
    """``π(· | s)`` for each row of ``features`` ``(n, C)``."""
    logits = idea_logits(torch.from_numpy(np.asarray(features, np.float64)),
                         torch.from_numpy(policy.bias).double(),
                         torch.from_numpy(policy.weight).double())
    return torch.softmax(logits, -1).numpy()


def sample_ideas(policy: IdeaPolicy, features: NDArray[np.float64], u: NDArray[np.float64]
                 ) -> list[int]:
    """One class per row of ``features``, by inverting ``π``'s CDF at the uniform ``u``
    (the same ``u`` gives the same class until the policy changes: common random numbers
    for comparing two policies)."""
    p = idea_probs(policy, features)
    cdf = np.cumsum(p, axis=1)
    return [min(int(np.searchsorted(row, x * row[-1], side="right")), len(row) - 1)
            for row, x in zip(cdf, np.asarray(u, np.float64), strict=True)]


def save_ideas(directory: str | Path, policy: IdeaPolicy) -> Path:
    """Write ``ideas.safetensors`` (float32) atomically."""
    tensors = {"bias": torch.from_numpy(policy.bias), "weight": torch.from_numpy(policy.weight)}
    path = Path(directory) / IDEAS_FILE
    write_bytes(path, st_save(tensors, metadata={"format": "vinci-ideas"}))
    return path


def load_ideas(directory: str | Path, n_classes: int) -> IdeaPolicy | None:
    """The idea policy of a model folder, or None when it has none; ModelFormatError naming
    the file when it is unreadable or does not fit the model's classes."""
    path = Path(directory) / IDEAS_FILE
    if not path.is_file():
        return None
    try:
        t = load_file(str(path))
    except (SafetensorError, OSError) as exc:
        raise ModelFormatError(f"{path}: unreadable idea policy ({exc})") from None
    if "bias" not in t or "weight" not in t:
        raise ModelFormatError(f"{path}: needs 'bias' and 'weight' tensors")
    bias = t["bias"].to(torch.float32).numpy()
    weight = t["weight"].to(torch.float32).numpy()
    if bias.shape != (n_classes,) or weight.shape != (n_classes, n_classes):
        raise ModelFormatError(f"{path}: an idea policy of shape {tuple(bias.shape)} does not "
                               f"fit the model's {n_classes} classes")
    try:
        return IdeaPolicy(bias, weight)
    except ValueError as exc:
        raise ModelFormatError(f"{path}: {exc}") from None
