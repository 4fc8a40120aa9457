"""A drawer as a prior over the next stroke: ``log p_prior(stroke | strokes so far)``.

Reward fine-tuning of a generative policy drifts to whatever its reward mis-scores (an agent
on ``creative`` learned one long line that the class bank mislabelled). Sequence Tutor
(Jaques et al. 2017, eq. 2) keeps the policy near its pre-trained model by paying
``r(s, a) + c · log p_prior(a | s)`` each step: the same idea as the KL penalty of RL
fine-tuning of language models. :class:`StrokePrior` gives that log-density for a growing
sketch, one decoder step per new row (:class:`~vinci_cli.model.scoring.IncrementalScorer`).

A class-conditional drawer is the uniform mixture of its classes, ``p(x) = (1/C) Σ_c
p(x | c)``; its next-row density is the classes' next-row densities weighted by how well
each explains the rows so far (Bayes' rule):
``p(x_t | x_<t) = Σ_c w_c p(x_t | x_<t, c)``, ``w_c ∝ p(x_<t | c)``. Summed over a sketch
(plus the end token) this is ``−log p(x)``, the per-step NLL of ``vinci score`` times the
number of targets. VAEs are read as decoders at the prior mean ``z = 0``, as ``vinci score``
reads them. Densities are over pixel offsets (the units of ``vinci score``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vinci_cli.model.classes import all_classes, has_classes
from vinci_cli.model.scoring import IncrementalScorer
from vinci_cli.model.sketch_rnn import SketchRNN
from vinci_cli.sketch.strokes import as_stroke3


def mixture_step(log_w: NDArray[np.float64], nll: NDArray[np.float64]
                 ) -> tuple[float, NDArray[np.float64]]:
    """One step of a uniform mixture: ``(log p(x_t | x_<t), log w')`` from the components'
    unnormalised log weights ``log w_c = log p(x_<t | c)`` and their NLLs of ``x_t``."""
    joint = log_w - nll
    return float(np.logaddexp.reduce(joint) - np.logaddexp.reduce(log_w)), joint


class StrokePrior:
    """The log-density of each next stroke-3 row (pixels) under a drawer, incrementally.

    ``reset(seed)`` starts a sketch (the seed's rows are read: they move the class weights
    but earn nothing); ``log_prob(row)`` returns ``log p(row | rows so far)`` and appends
    it; ``end_log_prob()`` is the log-probability of ending now.
    """

    def __init__(self, model: SketchRNN) -> None:
        self.models = all_classes(model) if has_classes(model) else [model]
        self.scorer = IncrementalScorer(self.models, batch=1)
        self.reset()

    def reset(self, seed: ArrayLike | None = None) -> None:
        self.scorer.reset()
        self._log_w = np.zeros(len(self.models), dtype=np.float64)
        if seed is not None:
            for row in as_stroke3(seed):
                self.log_prob(row)

    def log_prob(self, row: ArrayLike) -> float:
        """``log p(row | rows so far)`` (nats, pixel density) of one stroke-3 row."""
        nll = self.scorer.score(np.asarray(row, dtype=np.float32).reshape(1, 3))[:, 0]
        value, self._log_w = mixture_step(self._log_w, nll)
        return value

    def end_log_prob(self) -> float:
        """``log p(end | rows so far)``: the pen's end token as the next target."""
        return mixture_step(self._log_w, self.scorer.end_nll()[:, 0])[0]
