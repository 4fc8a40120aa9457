"""Class-conditional Sketch-RNN: one model per class by folding the class into the weights.

A class-conditional decoder reads ``[x, z, e_c]`` (stroke, latent, class embedding) and
starts from ``tanh(W [z, e_c] + b)``. With the class fixed, the embedding's share of both
affine maps is a constant, so it folds into their biases:
``b_ih' = b_ih + e_c · W_ih[5 + Z:]`` and ``b_init' = b_init + W_init[:, Z:] · e_c``. The
result, :func:`bind_class`, is an ordinary conditional Sketch-RNN of that class, exactly
equal to the class model for every z, so sampling, ``vinci score``, the likelihood bank,
the environment's encoder and DDPG's actor initialisation use it unchanged.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import torch

from vinci_cli.errors import ModelFormatError
from vinci_cli.model.ideas import sample_ideas
from vinci_cli.model.sampling import decoder_view
from vinci_cli.model.scoring import sketch_nll
from vinci_cli.model.sketch_rnn import SketchRNN
from vinci_cli.sketch.strokes import as_stroke3

DEFAULT_GUIDANCE = 1.0
"""Class guidance of a subject whose ``guidance`` is ``None`` (``vinci draw`` without
``--guidance``) when its model has classes and no weight of its own for the class
(``classes.class_guidance``): the embedded drawer's blank-page drawings are recognised as
their class most often at w 1 over all classes (docs/pretrain.md, "Class guidance"). The
battery, the creativity rewards and the agents keep w 0 (plain sampling, ``Subject``'s
default), the baselines their figures were measured against, unless asked (``FinetuneConfig.
guided``)."""


def has_classes(model: SketchRNN) -> bool:
    return bool(model.config.classes)


@torch.no_grad()
def bind_class(model: SketchRNN, label: int | str) -> SketchRNN:
    """The one-class model of ``label`` (index or name) folded out of ``model``."""
    cfg = model.config
    if not cfg.classes:
        raise ValueError("this model has no classes to choose from")
    index = model.label_index(label) if isinstance(label, str) else int(label)
    if not 0 <= index < len(cfg.classes):
        raise ValueError(f"class index {index} outside 0..{len(cfg.classes) - 1}")
    emb = model.class_embedding.weight[index]  # type: ignore[union-attr]
    bound = _bind_embedding(model, emb, index, cfg.classes[index])
    bound.latents = None if model.latents is None else model.latents.of_class(index)
    return bound


@torch.no_grad()
def bind_mean_class(model: SketchRNN) -> SketchRNN:
    """The model folded at the *mean* class embedding: one decoder for "no class given",
    which a single policy network can start from (DDPG's actor has no class input). It is
    not the class mixture (that is a density, :func:`all_classes`); it is the decoder whose
    class input is the centre of the classes."""
    if not model.config.classes:
        raise ValueError("this model has no classes to average")
    emb = model.class_embedding.weight.mean(dim=0)  # type: ignore[union-attr]
    bound = _bind_embedding(model, emb, None, "mean of classes")
    bound.latents = None if model.latents is None else model.latents.pooled()
    return bound


def _bind_embedding(model: SketchRNN, emb: torch.Tensor, index: int | None,
                    name: str) -> SketchRNN:
    """Fold the class embedding ``emb`` and class ``index``'s head correction (None: the
    mean of the classes') into an ordinary model."""
    cfg = model.config
    if cfg.layer_norm:
        raise ValueError("class binding needs a plain (not layer-norm) decoder")
    head = model.decoder.class_head
    delta_w, delta_b = head.folded(index) if head is not None else (0.0, 0.0)
    bound = SketchRNN(replace(cfg, classes=(), class_head_rank=0), metadata={
        **model.metadata, "name": name, "class": name,
        "class_of": model.metadata.get("name", "class-conditional model")},
        init_weights=False).to(model.device)
    src, dst = model.state_dict(), bound.state_dict()
    n_in = 5 + cfg.z_size
    for key in dst:
        if key == "decoder.cell.weight_ih":
            dst[key].copy_(src[key][:n_in])
        elif key == "decoder.cell.bias":
            dst[key].copy_(src[key] + emb @ src["decoder.cell.weight_ih"][n_in:])
        elif key == "decoder.init.weight":
            dst[key].copy_(src[key][:, : cfg.z_size])
        elif key == "decoder.init.bias":
            dst[key].copy_(src[key] + src["decoder.init.weight"][:, cfg.z_size:] @ emb)
        elif key == "decoder.output.weight":
            dst[key].copy_(src[key] + delta_w)
        elif key == "decoder.output.bias":
            dst[key].copy_(src[key] + delta_b)
        else:
            dst[key].copy_(src[key])
    bound.train(model.training)
    return bound


def all_classes(model: SketchRNN) -> list[SketchRNN]:
    """One bound model per class, in the model's class order."""
    return [bind_class(model, k) for k in range(len(model.config.classes))]


def fit_labels(model: SketchRNN, seed_strokes: np.ndarray, bank: Any = None) -> int:
    """The class whose model gives the seed the lowest per-step NLL (``vinci score``): what
    a seed "fits best" when no class is asked for. ``bank``: a ``ScoringBank`` of
    ``all_classes(model)`` kept by a caller that fits many drawings (the studio)."""
    seed = [np.asarray(seed_strokes, dtype=np.float32)]
    nll = bank.nll(seed) if bank is not None else sketch_nll(all_classes(model), seed)
    return int(np.argmin(nll[:, 0]))


def choose_labels(model: SketchRNN, seed_strokes: np.ndarray, n: int,
                  rng: np.random.Generator) -> list[int]:
    """Classes for ``n`` drawings with no class given. A model with a learnt idea policy
    (:mod:`vinci_cli.model.ideas`) draws each from ``π(c | seed)``; otherwise a blank page
    takes classes drawn at random and a seed the best-fitting class (:func:`fit_labels`) of
    the seed as the decoder reads it (:func:`~vinci_cli.model.sampling.decoder_view`)."""
    if model.ideas is not None:
        fits = class_fits(model, [seed_strokes])
        return sample_ideas(model.ideas, np.repeat(fits, n, axis=0), rng.random(n))
    if len(seed_strokes) == 0:
        return random_labels(model, n, rng)
    return [fit_labels(model, decoder_view(as_stroke3(seed_strokes)))] * n


def class_fits(model: SketchRNN, seeds: list[np.ndarray]) -> np.ndarray:
    """``f (n, C)``: minus each seed's per-step NLL (``vinci score``) under each class of
    ``model``, the seed as the decoder reads it; rows of zeros for blank pages. Its argmax is
    :func:`fit_labels`' class."""
    out = np.zeros((len(seeds), len(model.config.classes)))
    drawn = [i for i, s in enumerate(seeds) if len(s)]
    if drawn:
        views = [decoder_view(as_stroke3(seeds[i])) for i in drawn]
        out[drawn] = -sketch_nll(all_classes(model), views).T
    return out


def random_labels(model: SketchRNN, n: int, rng: np.random.Generator) -> list[int]:
    """``n`` classes drawn uniformly (``vinci draw`` with no ``--class``)."""
    return [int(k) for k in rng.integers(0, len(model.config.classes), size=n)]


CLASS_GUIDANCE = "class_guidance"
"""The metadata key of a class-conditional model's own class-guidance weight per class
(``{class: w}``; a bound one-class model inherits it), chosen by
``benchmarks/drawer_recognised.py --choose-guidance``: guidance helps classes that are
confused with each other and hurts those drawn as many similar strokes (docs/pretrain.md,
"Class guidance")."""


def class_guidance(model: SketchRNN, labels: Any, default: float) -> list[float]:
    """Each sketch's guidance weight: its class's entry in the model's
    :data:`CLASS_GUIDANCE` metadata, ``default`` where there is none. ``labels`` are class
    indices of a class-conditional model (one per sketch); a bound one-class model takes one
    ``labels`` entry per sketch too (any value), its own class for all. ModelFormatError
    names the metadata when it is not a map of class names to numbers >= 0."""
    table = model.metadata.get(CLASS_GUIDANCE)
    names = ([model.config.classes[int(k)] for k in labels] if model.config.classes
             else [model.metadata.get("class")] * len(labels))
    if table is None:
        return [float(default)] * len(names)
    if not isinstance(table, dict) or not all(
            isinstance(w, int | float) and not isinstance(w, bool) and np.isfinite(w) and w >= 0
            for w in table.values()):
        raise ModelFormatError(f"model {model.metadata.get('name', '?')}: metadata "
                               f"{CLASS_GUIDANCE!r} must map class names to numbers >= 0")
    return [float(table.get(c, default)) if c is not None else float(default) for c in names]
