"""Creativity rewards built on the class-model bank and a reference Sketch-RNN.

``recognizable``, ``novelty``, ``creative`` and ``torrance`` (docs/creativity.md gives every
rule and what each costs per call). All four are incremental: the sketch of an episode grows
by a row per step, so each keeps the decoder states of the prefix it has read
(:class:`vinci_cli.creativity.bank.PrefixScorer`) and feeds only the new rows; ``reset()``
(called by the environment at each episode start) drops them. All return values in
[-1, 1] and expose their parts as ``last_components``.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import numpy as np

from vinci_cli.creativity import bank as classify
from vinci_cli.creativity import measures
from vinci_cli.creativity.items import find_item
from vinci_cli.errors import InputError
from vinci_cli.model import store
from vinci_cli.model.classes import all_classes, choose_labels, has_classes
from vinci_cli.model.sampling import sample
from vinci_cli.seeding import torch_generator
from vinci_cli.sketch.strokes import as_stroke3, concat

EMPTY = -1.0
"""What every creativity reward gives a sketch with (almost) nothing drawn after its seed."""
MIN_INK = 30.0
"""Pixels of pen-down ink the sketch must add after its seed before any reward is earned (a
run of pen-up moves can look like a class to a Sketch-RNN bank; it is not a drawing)."""


# ----------------------------------------------------------------------------- pure rules


def recognisability(probs: np.ndarray, target: int | None) -> float:
    """How clearly the bank recognises the sketch, in [0, 1].

    With a target class: ``max(0, p_target − max_{c≠target} p_c)``; without: the margin
    ``p_best − p_second``.
    """
    if target is None:
        return float(classify.margin(probs))
    return max(0.0, classify.target_margin(probs, target))


def normalised_surprise(nll: float, mean: float, std: float, spread: float) -> float:
    """Surprise in (-1, 1): ``tanh((nll − mean) / (spread · std))``.

    ``mean``/``std`` are the reference model's per-step NLL on its own samples (τ = 1), so a
    sketch as typical as the reference's own drawings scores 0, one ``spread`` standard
    deviations more surprising scores tanh(1) ≈ 0.76; smooth, so every step has a slope.
    """
    if not math.isfinite(nll):
        return 1.0
    return float(math.tanh((nll - mean) / (spread * max(std, 1e-6))))


def combine(recog: float, novel: float, rule: str = "harmonic") -> float:
    """The ``creative`` rule: recognisable *and* novel, mapped to [-1, 1].

    ``recog`` in [0, 1], ``novel`` in [-1, 1] (taken to ``(novel + 1) / 2`` in [0, 1]).
    ``harmonic``: ``2·r·n / (r + n)``, ``product``: ``r·n``; the result ``c`` in [0, 1] is
    returned as ``2c − 1``. Both are 0 (→ −1) when either part is 0 and 1 only when both
    are, so a drawing must be recognisable *and* surprising to score high. (The reward
    also gates: an unrecognised sketch gets −1 before this rule is applied.)
    """
    r = float(np.clip(recog, 0.0, 1.0))
    n = float(np.clip((novel + 1.0) / 2.0, 0.0, 1.0))
    if rule == "harmonic":
        c = 0.0 if r + n <= 0 else 2.0 * r * n / (r + n)
    elif rule == "product":
        c = r * n
    else:
        raise InputError(f"--reward-opt rule={rule!r}: use harmonic or product")
    return 2.0 * c - 1.0


# ----------------------------------------------------------------------------- shared parts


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


@lru_cache(maxsize=8)
def _reference(spec: str) -> Any:
    return store.load_model(spec)


@lru_cache(maxsize=8)
def _reference_models(spec: str) -> tuple[Any, ...]:
    """The models whose uniform mixture is the reference density: a class-conditional
    model's classes (bound one by one), else the model itself."""
    model = _reference(spec)
    return tuple(all_classes(model)) if has_classes(model) else (model,)


def _reference_sample(spec: str, n: int, temperature: float, seed: int,
                      seed_strokes: Any = None) -> list[np.ndarray]:
    """``n`` drawings of the reference model (a class model: classes drawn at random on a
    blank page, the best-fitting class after a seed, as ``vinci draw`` chooses them)."""
    model = _reference(spec)
    labels = None
    if has_classes(model):
        blank = np.zeros((0, 3), dtype=np.float32) if seed_strokes is None else seed_strokes
        labels = choose_labels(model, as_stroke3(blank), n, np.random.default_rng(seed))
    return sample(model, n, seed_strokes=seed_strokes, temperature=temperature,
                  labels=labels, generator=torch_generator(seed))


@lru_cache(maxsize=32)
def _reference_norms(spec: str, samples: int, seed: int) -> tuple[float, float]:
    """Mean and std of the reference model's per-step NLL on its own samples (τ = 1)."""
    drawn = _reference_sample(spec, samples, 1.0, seed)
    steps = classify.step_nlls_many(list(_reference_models(spec)), drawn)
    vals = np.array([classify.mixture_conditional_nll([m[j] for m in steps], 0)
                     for j in range(len(drawn))])
    vals = vals[np.isfinite(vals)]
    return float(vals.mean()), float(vals.std())


def _stroke3(sketch: Any) -> tuple[np.ndarray, int]:
    s3 = as_stroke3(sketch.stroke3()) if hasattr(sketch, "stroke3") else as_stroke3(
        sketch.strokes[:, :3]
    )
    return s3, int(getattr(sketch, "n_seed", 0))


class _Recogniser:
    """The bank's verdict on a growing sketch, incrementally."""

    def __init__(self, bank: classify.ClassBank) -> None:
        self.bank = bank
        self.scorer = classify.PrefixScorer(bank.scoring)

    def reset(self) -> None:
        self.scorer.reset()

    def steps(self, s3: np.ndarray) -> list[classify.StepNLL]:
        return self.scorer.steps(s3)

    def verdict(self, s3: np.ndarray) -> classify.Classification:
        return self.bank.verdict(self.scorer.nll(s3))


class _Surprise:
    """The reference model's per-step NLL of the rows after the seed, incrementally."""

    def __init__(self, reference: str, spread: float, norm_samples: int) -> None:
        self.mean, self.std = _reference_norms(reference, norm_samples, 0)
        self.spread = spread
        self.scorer = classify.PrefixScorer(list(_reference_models(reference)))

    def reset(self) -> None:
        self.scorer.reset()

    def nll(self, s3: np.ndarray, n_seed: int) -> float:
        return classify.mixture_conditional_nll(self.scorer.steps(s3), n_seed)

    def score(self, s3: np.ndarray, n_seed: int) -> tuple[float, float]:
        nll = self.nll(s3, n_seed)
        return normalised_surprise(nll, self.mean, self.std, self.spread), nll


def _check_min_ink(min_ink: float) -> float:
    if not (math.isfinite(min_ink) and min_ink >= 0):
        raise InputError(f"--reward-opt min_ink={min_ink}: must be >= 0 pixels")
    return float(min_ink)


def _check_spread(spread: float) -> None:
    if not (math.isfinite(spread) and spread > 0):
        raise InputError(f"--reward-opt spread={spread}: must be > 0")


# ----------------------------------------------------------------------------- the rewards


class Recognizable:
    """recognizable: the class bank's probability margin for a target class (or the best)."""

    description = (
        "class-bank margin p_target - max p_other in [-1, 1] (no target: 2*(p_best - "
        "p_second) - 1); bank = folder or NAME,NAME,... of class models"
    )

    def __init__(
        self,
        bank: str,
        target: str = "",
        beta: float | None = None,
        min_margin: float | None = None,
        max_nll: float | None = None,
        min_ink: float = MIN_INK,
    ) -> None:
        self.min_ink = _check_min_ink(min_ink)
        self.recogniser = _Recogniser(_bank(bank, beta, min_margin, max_nll))
        self.target = self.recogniser.bank.index(target) if target else None
        self.last_components: dict[str, float] = {}

    def reset(self) -> None:
        self.recogniser.reset()

    def __call__(self, sketch: Any) -> float:
        s3, n_seed = _stroke3(sketch)
        if measures.added_ink(s3, n_seed) < self.min_ink:
            return EMPTY
        v = self.recogniser.verdict(s3)
        if self.target is None:
            value = 2.0 * v.margin - 1.0
        else:
            value = classify.target_margin(v.probs, self.target)
        self.last_components = {"margin": v.margin, "p_best": float(v.probs.max())}
        return float(value)


class Novelty:
    """novelty: surprise under a reference model given the seed, gated by recognition."""

    description = (
        "tanh of the reference model's NLL/step of the rows after the seed, in std units of "
        "its own samples' NLL; -1 unless the class bank recognises the sketch"
    )

    def __init__(
        self,
        bank: str,
        reference: str = "default",
        spread: float = 2.0,
        beta: float | None = None,
        min_margin: float | None = None,
        max_nll: float | None = None,
        norm_samples: int = 16,
        min_ink: float = MIN_INK,
    ) -> None:
        self.min_ink = _check_min_ink(min_ink)
        _check_spread(spread)
        self.surprise = _Surprise(reference, spread, norm_samples)
        self.recogniser = _Recogniser(_bank(bank, beta, min_margin, max_nll))
        self.last_components: dict[str, float] = {}

    def reset(self) -> None:
        self.surprise.reset()
        self.recogniser.reset()

    def __call__(self, sketch: Any) -> float:
        s3, n_seed = _stroke3(sketch)
        if measures.added_ink(s3, n_seed) < self.min_ink:
            return EMPTY
        novel, _ = self.surprise.score(s3, n_seed)
        v = self.recogniser.verdict(s3)
        self.last_components = {"surprise": novel, "margin": v.margin}
        return novel if v.recognised else EMPTY


class Creative:
    """creative: recognisable and novel at once (harmonic mean or product of the two)."""

    description = (
        "2*H(r, n) - 1 with r the class-bank margin (for target, if given) and n the "
        "novelty in [0, 1]; H the harmonic mean (rule=harmonic) or r*n (product); -1 unless "
        "recognised"
    )

    def __init__(
        self,
        bank: str,
        target: str = "",
        reference: str = "default",
        rule: str = "harmonic",
        spread: float = 2.0,
        beta: float | None = None,
        min_margin: float | None = None,
        max_nll: float | None = None,
        norm_samples: int = 16,
        min_ink: float = MIN_INK,
    ) -> None:
        self.min_ink = _check_min_ink(min_ink)
        _check_spread(spread)
        combine(0.5, 0.0, rule)  # reject an unknown rule now, not at the first step
        self.rule = rule
        self.recogniser = _Recogniser(_bank(bank, beta, min_margin, max_nll))
        self.target = self.recogniser.bank.index(target) if target else None
        self.surprise = _Surprise(reference, spread, norm_samples)
        self.last_components: dict[str, float] = {}

    def reset(self) -> None:
        self.recogniser.reset()
        self.surprise.reset()

    def __call__(self, sketch: Any) -> float:
        s3, n_seed = _stroke3(sketch)
        if measures.added_ink(s3, n_seed) < self.min_ink:
            return EMPTY
        v = self.recogniser.verdict(s3)
        r = recognisability(v.probs, self.target)
        novel, _ = self.surprise.score(s3, n_seed)
        self.last_components = {"recognisability": r, "novelty": novel}
        if not v.recognised:
            return EMPTY
        return combine(r, novel, self.rule)


class Torrance:
    """torrance: the Torrance composite of one response to a battery item, squashed by tanh.

    A sketch without seed rows is scored as if it had been drawn after the item's figure.
    """

    description = (
        "tanh of the TTCT-style composite (mean z of fluency, flexibility, originality, "
        "surprise, elaboration, closure) of the sketch as a response to item, against a "
        "population the reference model draws on that item"
    )

    def __init__(
        self,
        bank: str,
        item: str = "construction",
        reference: str = "default",
        population: int = 16,
        temperature: float = 1.0,
        beta: float | None = None,
        min_margin: float | None = None,
        max_nll: float | None = None,
        seed: int = 0,
        min_ink: float = MIN_INK,
    ) -> None:
        self.min_ink = _check_min_ink(min_ink)
        if population < 2:
            raise InputError(f"--reward-opt population={population}: must be at least 2")
        self.item = find_item(item)
        self.cfg = measures.ScoringConfig()
        self.bank = _bank(bank, beta, min_margin, max_nll)
        self.recogniser = _Recogniser(self.bank)
        self.surprise = classify.PrefixScorer(list(_reference_models(reference)))
        self.shares, self.norms = _population(
            item, reference, bank, beta, min_margin, max_nll, population, temperature, seed
        )
        self.last_components: dict[str, float] = {}

    def reset(self) -> None:
        self.recogniser.reset()
        self.surprise.reset()

    def __call__(self, sketch: Any) -> float:
        s3, n_seed = _stroke3(sketch)
        if measures.added_ink(s3, n_seed) < self.min_ink:
            return EMPTY
        if n_seed == 0:
            # Drawn on a blank page (the trainer gave no seed): score it as drawn after the
            # item's figure, so that the test can still be the reward.
            s3, n_seed = concat(self.item.seed, s3), len(self.item.seed)
        steps = self.recogniser.steps(s3)
        ref_steps = self.surprise.steps(s3)
        m = _response_row(self.item, s3, n_seed, steps, ref_steps, self.bank, self.cfg,
                          self.shares)
        if m["surprise"] is None:
            m["surprise"] = self.norms.low_surprise
        z = measures.composite([m], self.norms.norms)
        self.last_components = {k: float(v) for k, v in m.items() if v is not None}
        return float(math.tanh(z)) if z is not None else EMPTY


class _PopNorms:
    def __init__(self, norms: Any, low_surprise: float | None) -> None:
        self.norms = norms
        self.low_surprise = low_surprise


def _response_row(item, s3, n_seed, steps, ref_steps, bank, cfg, shares) -> dict:
    """One response's Torrance measures (a population of one subject: it is a new class)."""
    final = bank.prefix_verdicts(steps, [len(s3)])[0]
    valid = bool(measures.builds_on_seed(s3, n_seed, cfg).ok and final.recognised)
    first = None
    if valid:
        ends = measures.stroke_ends(s3, n_seed)
        for k, v in zip(ends, bank.prefix_verdicts(steps, ends), strict=True):
            if v.recognised and v.label == final.label:
                first = k
                break
    elab = measures.elaboration(s3, first)
    closure = (
        measures.premature_closure(s3, n_seed, item.gap, cfg).score
        if item.gap is not None else None
    )
    orig = measures.originality_points(shares.get(final.label, 0.0), cfg) if valid else 0
    surprise = classify.mixture_conditional_nll(ref_steps, n_seed) if valid else None
    return measures.response_measures(valid, True, orig, surprise, elab.strokes, closure)


@lru_cache(maxsize=16)
def _population(item_name, reference, bank_spec, beta, min_margin, max_nll, n, temperature,
                seed):
    """Class shares and norms of ``n`` responses the reference model draws on the item."""
    item = find_item(item_name)
    bank = _bank(bank_spec, beta, min_margin, max_nll)
    cfg = measures.ScoringConfig()
    drawn = _reference_sample(reference, n, temperature, seed, seed_strokes=item.seed)
    drawn = [as_stroke3(d) for d in drawn]
    steps = bank.steps(drawn)
    per_model = classify.step_nlls_many(list(_reference_models(reference)), drawn)
    ref_steps = [[m[j] for m in per_model] for j in range(len(drawn))]
    labels = []
    for j, d in enumerate(drawn):
        v = bank.prefix_verdicts([s[j] for s in steps], [len(d)])[0]
        if measures.builds_on_seed(d, len(item.seed), cfg).ok and v.recognised:
            labels.append(v.label)
    shares = measures.class_shares(labels)
    rows = [
        _response_row(item, d, len(item.seed), [s[j] for s in steps], ref_steps[j], bank, cfg,
                      shares)
        for j, d in enumerate(drawn)
    ]
    filled = measures.fill_surprise(rows)
    known = [r["surprise"] for r in rows if r["surprise"] is not None]
    return shares, _PopNorms(measures.norms(filled), min(known) if known else None)
