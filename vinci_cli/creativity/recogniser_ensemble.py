"""Recognisers combined: the product of experts of networks trained on the same outputs
(:class:`~vinci_cli.creativity.recogniser.Ensemble`), calibrated again as one.

The members must have the classes, the "none" outputs and the split of the negative classes
of one training recipe (each was trained by ``vinci recogniser train`` with the same
``--negatives`` and split seed). Their logits are summed as log-probabilities with equal
weights — chosen before any member was trained, so nothing is tuned on the test drawings —
then one temperature and the recognition threshold are fitted on the validation split exactly
as a training fits its own (:mod:`vinci_cli.creativity.recogniser_train`): the first member's
validation items, which every member's training drew from the same seed and data.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from vinci_cli.creativity.recogniser import Ensemble, Recogniser, softmax_t
from vinci_cli.creativity.recogniser_augment import Augment
from vinci_cli.creativity.recogniser_train import (
    HUMAN,
    POSITIVE,
    Negatives,
    TrainConfig,
    choose_threshold,
    fit_temperature,
    nll,
    validation_lines,
)
from vinci_cli.errors import InputError
from vinci_cli.sketch.labelled import LabelledSet
from vinci_cli.sketch.strokes import polylines_to_stroke3

SAME = ("held_out_negatives", "validation_negatives")
"""Metadata the members must share (the split of the negative classes)."""


def member_config(rec: Recogniser, where: str) -> TrainConfig:
    """The training configuration a member recorded (its validation split's recipe)."""
    doc = (rec.metadata.get("training") or {}).get("config")
    if not isinstance(doc, dict):
        raise InputError(f"{where}: records no training configuration (not trained by "
                         "`vinci recogniser train`)")
    keys = ("seed", "split_seed", "held_out", "valid_classes", "valid_extra",
            "jitter_scribbles")
    try:
        kw: dict[str, Any] = {k: doc[k] for k in keys if k in doc}
        if isinstance(doc.get("augment"), dict):  # the partial drawings' share and turns
            aug = dict(doc["augment"])
            aug["partial"] = tuple(aug.get("partial", Augment().partial))
            kw["augment"] = Augment(**aug)
        return TrainConfig(**kw)
    except (TypeError, InputError) as exc:
        raise InputError(f"{where}: its training configuration is unreadable ({exc})") from None


def check_members(members: Sequence[Recogniser], names: Sequence[str]) -> None:
    """:class:`InputError` naming the member that differs from the first."""
    if len(members) < 2:
        raise InputError(f"combine needs at least 2 recognisers, got {len(members)}")
    first = members[0]
    for rec, name in zip(members[1:], names[1:], strict=True):
        if rec.classes != first.classes:
            raise InputError(f"{name}: its classes differ from {names[0]}'s")
        if rec.none_outputs != first.none_outputs:
            raise InputError(f"{name}: {rec.none_outputs} 'none' outputs, {names[0]} has "
                             f"{first.none_outputs}")
        for key in SAME:
            if rec.metadata.get(key) != first.metadata.get(key):
                raise InputError(f"{name}: its {key.replace('_', ' ')} differ from "
                                 f"{names[0]}'s (train the members on one split)")
        if isinstance(rec.net, Ensemble):
            raise InputError(f"{name}: is an ensemble already; combine its members")
    if isinstance(first.net, Ensemble):
        raise InputError(f"{names[0]}: is an ensemble already; combine its members")


def combine(members: Sequence[Recogniser], names: Sequence[str], data: LabelledSet,
            negatives: Negatives) -> Recogniser:
    """The members as one :class:`Recogniser` (an :class:`Ensemble`), its temperature and
    threshold fitted on the validation split of the first member's recipe; ``names`` name
    the members in errors and in the metadata."""
    check_members(members, names)
    first = members[0]
    if tuple(data.classes) != first.classes:
        raise InputError(f"--data: its classes {list(data.classes)} are not the "
                         f"recognisers' {list(first.classes)}")
    config = member_config(first, names[0])
    if list(negatives.split.held_out) != list(first.metadata.get("held_out_negatives", [])):
        raise InputError("--negatives: its held-out classes are not the recognisers' (another "
                         "folder or split seed)")
    n_cls = len(first.classes)
    lines, y, kinds = validation_lines(data, negatives, config)
    sketches = [polylines_to_stroke3(p) for p in lines]
    net = Ensemble([m.net for m in members])
    rec = Recogniser(net, first.classes, 1.0, 0.5, none_outputs=first.none_outputs)
    logits = rec.logits(sketches)
    temperature = fit_temperature(logits, y, n_cls)
    threshold = choose_threshold(softmax_t(logits, temperature, n_cls), y, kinds == HUMAN,
                                 n_cls)
    pos = kinds == POSITIVE
    meta: dict[str, Any] = {key: first.metadata.get(key) for key in SAME}
    meta["training"] = {
        "how": ("the product of experts of the members (their log-probabilities summed with "
                "equal weights), calibrated by `vinci recogniser combine` on the first "
                "member's validation split"),
        "valid_items": len(y),
        "valid_nll_before_calibration": nll(logits, y, 1.0, n_cls),
        "valid_nll_after_calibration": nll(logits, y, temperature, n_cls),
        "valid_class_acc": float(np.mean(
            softmax_t(logits, 1.0, n_cls).argmax(axis=1)[pos] == y[pos])),
        "members": [{"name": str(name), "temperature": m.temperature,
                     "threshold": m.threshold, "training": m.metadata.get("training")}
                    for m, name in zip(members, names, strict=True)],
    }
    if "none_outputs" in (first.metadata.get("training") or {}):
        meta["training"]["none_outputs"] = first.metadata["training"]["none_outputs"]
    return Recogniser(net, first.classes, temperature, threshold, meta,
                      none_outputs=first.none_outputs)
