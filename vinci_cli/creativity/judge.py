"""The judge of the battery: what class a response is, and whether it is recognised at all.

Two judges give the same :class:`~vinci_cli.creativity.bank.Classification` verdicts, on
each whole response and on its prefixes (the first recognisable prefix scores elaboration):

- :class:`RecogniserJudge` — the recogniser (:mod:`vinci_cli.creativity.recogniser`),
  trained on what the teachers draw and on people's drawings of other classes, with its
  "none of these" output; a response is recognised when the most probable output is a
  class with a calibrated probability of at least the recogniser's threshold.
- :class:`BankJudge` — the likelihood bank (:class:`~vinci_cli.creativity.bank.ClassBank`):
  the class model with the lowest per-step NLL, recognised by its probability margin.

On people's drawings the recogniser agrees with the human labels far more often than the
bank (docs/torrance.md, "The judge"), so ``vinci torrance`` uses it unless told otherwise.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike

from vinci_cli.creativity.bank import ClassBank, Classification
from vinci_cli.creativity.recogniser import NONE, Recogniser
from vinci_cli.sketch.strokes import as_stroke3

Verdicts = list[tuple[Classification, list[Classification]]]
"""Per response: the verdict on the whole drawing and on each asked prefix."""


class Judge(Protocol):
    names: list[str]
    """The classes a verdict can name."""

    def verdicts(self, sketches: Sequence[ArrayLike], prefix_ends: Sequence[Sequence[int]],
                 on_batch: Callable[[], None] | None = None) -> Verdicts: ...

    def describe(self) -> dict[str, Any]: ...


class BankJudge:
    """Verdicts of a likelihood bank."""

    def __init__(self, bank: ClassBank) -> None:
        self.bank = bank
        self.names = list(bank.names)

    def verdicts(self, sketches: Sequence[ArrayLike], prefix_ends: Sequence[Sequence[int]],
                 on_batch: Callable[[], None] | None = None) -> Verdicts:
        sketches = [as_stroke3(s) for s in sketches]
        steps = self.bank.steps(sketches, on_batch=on_batch)
        out: Verdicts = []
        for j, s3 in enumerate(sketches):
            per_model = [steps[m][j] for m in range(len(self.bank))]
            final = self.bank.prefix_verdicts(per_model, [len(s3)])[0]
            ends = list(prefix_ends[j])
            out.append((final, self.bank.prefix_verdicts(per_model, ends) if ends else []))
        return out

    def describe(self) -> dict[str, Any]:
        c = self.bank.config
        return {"judge": "bank", "classes": self.names, "beta": c.beta,
                "min_margin": c.min_margin, "max_nll": c.max_nll}


def recogniser_verdict(rec: Recogniser, row: np.ndarray) -> Classification:
    """A recogniser's probability row as a :class:`Classification` (``nll`` is NaN: no
    likelihood). ``label`` is the most probable *class* even when "none" wins; whether
    it counts is ``recognised``."""
    k = len(rec.classes)
    order = np.argsort(-row, kind="stable")
    best_class = int(np.argmax(row[:k]))
    top = int(order[0])
    margin = float(row[order[0]] - row[order[1]]) if len(row) > 1 else 1.0
    recognised = rec.labels[top] != NONE and float(row[top]) >= rec.threshold
    return Classification(rec.classes[best_class], best_class, row[:k].astype(np.float64),
                          margin, np.full(k, np.nan), bool(recognised))


class RecogniserJudge:
    """Verdicts of the recogniser (every prefix judged in the same batches)."""

    def __init__(self, recogniser: Recogniser, batch: int = 256) -> None:
        self.recogniser = recogniser
        self.names = list(recogniser.classes)
        self.batch = batch

    def verdicts(self, sketches: Sequence[ArrayLike], prefix_ends: Sequence[Sequence[int]],
                 on_batch: Callable[[], None] | None = None) -> Verdicts:
        sketches = [as_stroke3(s) for s in sketches]
        flat = list(sketches) + [s[:k] for s, ends in zip(sketches, prefix_ends, strict=True)
                                 for k in ends]
        rows = []
        for a in range(0, len(flat), self.batch):
            rows.append(self.recogniser.probabilities(flat[a:a + self.batch]))
            if on_batch is not None and a < len(sketches):
                on_batch()
        probs = np.concatenate(rows) if rows else np.zeros((0, len(self.names) + 1))
        out: Verdicts = []
        at = len(sketches)
        for j, ends in enumerate(prefix_ends):
            pre = [recogniser_verdict(self.recogniser, probs[at + i]) for i in range(len(ends))]
            at += len(ends)
            out.append((recogniser_verdict(self.recogniser, probs[j]), pre))
        return out

    def describe(self) -> dict[str, Any]:
        r = self.recogniser
        return {"judge": "recogniser", "classes": self.names, "threshold": r.threshold,
                "temperature": r.temperature,
                "made_by": r.metadata.get("made_by") or r.metadata.get("trained_by")}
