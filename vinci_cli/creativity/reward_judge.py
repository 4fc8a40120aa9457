"""The creativity rewards' judge: which one the options name, loaded once per process, and
its verdicts on one growing sketch.

``judge_spec`` turns the rewards' ``judge``/``recogniser``/``bank``/``beta``/``min_margin``/
``max_nll`` options into a :class:`JudgeSpec` (one-line InputErrors naming the option);
``reader(spec)`` gives the per-reward reader: the bank's (incremental, one decoder step per
new row, the numbers the rewards had before the judge option) or the recogniser's (the whole
sketch rasterised at each call; it cannot reuse a prefix's raster). Both give a
:class:`Reading` for ``recognizable``/``novelty``/``creative`` and the battery's
:class:`~vinci_cli.creativity.bank.Classification` verdicts, with prefix verdicts, for
``torrance``; ``judge_many`` judges ``torrance``'s population by the same judge, batched.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import NamedTuple

import numpy as np

from vinci_cli.creativity import bank as classify
from vinci_cli.creativity import measures
from vinci_cli.creativity.bank import Classification
from vinci_cli.creativity.judge import RecogniserJudge, recogniser_verdict
from vinci_cli.creativity.recogniser import Recogniser, load_recogniser
from vinci_cli.errors import InputError

JUDGES = ("auto", "recogniser", "bank")
OPTIONS_HELP = (
    "``judge``: who says what the sketch is: recogniser, bank, or auto (the bank when bank "
    "is given, else the recogniser); ``recogniser``: a recogniser folder for "
    "judge=recogniser (empty: the embedded one); ``bank``: class models for judge=bank, a "
    "folder or NAME,NAME,… (store: every model in the store); ``beta``: the bank's softmax "
    "inverse temperature (judge=bank only); ``min_margin``: the bank's probability margin to "
    "count as recognised (judge=bank only); ``max_nll``: also require the bank's best "
    "NLL/step to be at most this (judge=bank only); ``min_ink``: pixels of pen-down ink the "
    "sketch must add after its seed to earn more than -1"
)
"""The options every creativity reward shares, as ``vinci rewards show`` lists them."""
BANK_ONLY = ("beta", "min_margin", "max_nll")
"""Options of the bank's recognition rule; the recogniser has its own calibrated threshold."""


@dataclass(frozen=True)
class JudgeSpec:
    """Who says what the sketch is: ``kind`` ``"recogniser"`` (folder ``recogniser``, ""
    = the embedded one) or ``"bank"`` (``bank`` with its rule). Hashable: it keys the
    per-process caches."""

    kind: str
    recogniser: str = ""
    bank: str = ""
    beta: float | None = None
    min_margin: float | None = None
    max_nll: float | None = None


def judge_spec(judge: str = "auto", recogniser: str = "", bank: str = "",
               beta: float | None = None, min_margin: float | None = None,
               max_nll: float | None = None) -> JudgeSpec:
    """The reward options' judge, as ``vinci torrance`` picks it: ``auto`` is the bank when
    ``bank`` is given, else the recogniser. InputError naming the option otherwise."""
    if judge not in JUDGES:
        raise InputError(f"--reward-opt judge={judge!r}: use auto, recogniser or bank")
    kind = ("bank" if bank else "recogniser") if judge == "auto" else judge
    if kind == "bank":
        if not bank:
            raise InputError("--reward-opt judge=bank needs --reward-opt bank=DIR_OR_MODELS")
        if recogniser:
            raise InputError("--reward-opt recogniser goes with judge=recogniser, not bank")
        return JudgeSpec("bank", bank=bank, beta=beta, min_margin=min_margin, max_nll=max_nll)
    if bank:
        raise InputError("--reward-opt bank goes with judge=bank (or auto), not recogniser")
    for name, value in zip(BANK_ONLY, (beta, min_margin, max_nll), strict=True):
        if value is not None:
            raise InputError(f"--reward-opt {name}={value}: applies to the bank judge only "
                             "(the recogniser has its own threshold); give bank=…")
    return JudgeSpec("recogniser", recogniser=recogniser)


@lru_cache(maxsize=8)
def _bank(spec: str, beta: float | None, min_margin: float | None,
          max_nll: float | None = None) -> classify.ClassBank:
    """Banks are loaded once per process (24 models take a second or two); ``spec`` is a
    folder of class models or ``NAME,NAME,…`` (``store`` = every model in the store)."""
    cfg = classify.BankConfig(
        **{k: v for k, v in {"beta": beta, "min_margin": min_margin, "max_nll": max_nll}.items()
           if v is not None}
    )
    return classify.ClassBank.load(classify.default_bank_spec() if spec == "store" else spec,
                                   cfg)


@lru_cache(maxsize=4)
def _recogniser(folder: str) -> Recogniser:
    """Recognisers are loaded once per process; "" is the embedded one (as ``vinci torrance``
    without ``--recogniser``)."""
    return load_recogniser(Path(folder).expanduser() if folder else None)


class Reading(NamedTuple):
    """A judge's verdict on the whole sketch, as the rewards use it."""

    probs: np.ndarray
    """The outputs a margin is taken over: the bank's classes, or the recogniser's classes
    and its final "none" (so "none" is a competitor)."""
    best: int
    """The most probable class."""
    margin: float
    """``max(0, p_best − max over every other output)``, in [0, 1]."""
    recognised: bool
    p_none: float | None
    """The recogniser's "none of these" probability (None for the bank)."""

    def target_margin(self, target: int) -> float:
        """``p_target − max over every other output``, in [−1, 1]."""
        return classify.target_margin(self.probs, target)

    def recognisability(self, target: int | None) -> float:
        return self.margin if target is None else max(0.0, self.target_margin(target))

    def label(self, names: Callable[[int], str]) -> str | None:
        """The recognised class's name (``names`` maps an index to it), None if none."""
        return names(self.best) if self.recognised else None

    def components(self) -> dict[str, float]:
        out = {"margin": self.margin, "p_best": float(self.probs[self.best])}
        return out if self.p_none is None else {**out, "p_none": self.p_none}


PrefixVerdicts = Callable[[Sequence[int]], list[Classification]]


class _BankReader:
    """The bank's verdicts on a growing sketch, incrementally (one decoder step per row)."""

    def __init__(self, bank: classify.ClassBank) -> None:
        self.bank = bank
        self.scorer = classify.PrefixScorer(bank.scoring)

    def index(self, name: str) -> int:
        return self.bank.index(name)

    def name(self, index: int) -> str:
        return self.bank.names[index]

    def reset(self) -> None:
        self.scorer.reset()

    def read(self, s3: np.ndarray) -> Reading:
        v = self.bank.verdict(self.scorer.nll(s3))
        return Reading(v.probs, v.index, v.margin, v.recognised, None)

    def judged(self, s3: np.ndarray) -> tuple[Classification, PrefixVerdicts]:
        steps = self.scorer.steps(s3)
        final = self.bank.prefix_verdicts(steps, [len(s3)])[0]
        return final, lambda ends: self.bank.prefix_verdicts(steps, ends)


class _RecogniserReader:
    """The recogniser's verdicts: the whole sketch rasterised once per call. Prefix verdicts
    (``torrance``'s elaboration) are kept while the sketch only grows, since a prefix's
    raster never changes; ``reset()`` drops them."""

    def __init__(self, rec: Recogniser) -> None:
        self.rec = rec
        self.reset()

    def index(self, name: str) -> int:
        try:
            return self.rec.classes.index(name)
        except ValueError:
            raise InputError(f"--reward-opt target={name!r}: not a class of the recogniser; "
                             f"classes: {', '.join(self.rec.classes)}") from None

    def name(self, index: int) -> str:
        return self.rec.classes[index]

    def reset(self) -> None:
        self._rows = np.zeros((0, 3), dtype=np.float32)
        self._seen: dict[int, Classification] = {}

    def read(self, s3: np.ndarray) -> Reading:
        row = self.rec.probabilities([s3])[0]
        v = recogniser_verdict(self.rec, row)
        return Reading(row, v.index, max(0.0, classify.target_margin(row, v.index)),
                       v.recognised, float(row[-1]))

    def _verdicts(self, s3: np.ndarray, ends: Sequence[int]) -> list[Classification]:
        k = len(self._rows)
        if len(s3) < k or not np.array_equal(s3[:k], self._rows):
            self.reset()
        self._rows = s3.copy()
        new = sorted({e for e in ends if e not in self._seen})
        if new:
            probs = self.rec.probabilities([s3[:e] for e in new])
            self._seen.update({e: recogniser_verdict(self.rec, p)
                               for e, p in zip(new, probs, strict=True)})
        return [self._seen[e] for e in ends]

    def judged(self, s3: np.ndarray) -> tuple[Classification, PrefixVerdicts]:
        final = self._verdicts(s3, [len(s3)])[0]
        return final, lambda ends: self._verdicts(s3, ends)


Reader = _BankReader | _RecogniserReader


def reader(spec: JudgeSpec) -> Reader:
    """A fresh reader (its cache is per reward instance) on the process-wide judge."""
    if spec.kind == "bank":
        return _BankReader(_bank(spec.bank, spec.beta, spec.min_margin, spec.max_nll))
    return _RecogniserReader(_recogniser(spec.recogniser))


def judge_many(spec: JudgeSpec, drawn: list[np.ndarray],
               n_seed: int) -> list[tuple[Classification, PrefixVerdicts]]:
    """Each drawing's verdict and prefix verdicts, by the reward's own judge, batched."""
    if spec.kind == "bank":
        bank = _bank(spec.bank, spec.beta, spec.min_margin, spec.max_nll)
        steps = bank.steps(drawn)

        def bank_row(j: int) -> tuple[Classification, PrefixVerdicts]:
            per_model = [s[j] for s in steps]
            final = bank.prefix_verdicts(per_model, [len(drawn[j])])[0]
            return final, lambda ends: bank.prefix_verdicts(per_model, ends)

        return [bank_row(j) for j in range(len(drawn))]
    ends = [measures.stroke_ends(d, n_seed) for d in drawn]
    out: list[tuple[Classification, PrefixVerdicts]] = []
    for e, (final, pre) in zip(ends, RecogniserJudge(_recogniser(spec.recogniser))
                               .verdicts(drawn, ends), strict=True):
        by_end = dict(zip(e, pre, strict=True))
        out.append((final, lambda asked, by_end=by_end: [by_end[k] for k in asked]))
    return out
