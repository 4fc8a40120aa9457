"""Creativity rewards judged by the raster recogniser (default) or a class-model bank.

``recognizable``, ``novelty``, ``creative`` and ``torrance`` (docs/creativity.md gives every
rule and what each costs per call). The judge (``judge=auto|recogniser|bank``) says what the
sketch is and whether it is recognised: the recogniser, which rasterises the whole sketch at
each call, is the default because the bank's likelihood was fooled by one long line; the
bank keeps its exact numbers. All four are incremental: the sketch of an episode grows by a
row per step, so the bank and the reference Sketch-RNN keep the decoder states of the prefix
they have read (:class:`vinci_cli.creativity.bank.PrefixScorer`) and feed only the new rows;
``reset()`` (called by the environment at each episode start) drops them. All return values
in [-1, 1], expose their parts as ``last_components`` and the class the judge recognised as
``last_label`` (None when it recognised none), which ``vinci finetune``'s class-rarity bonus
counts.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any, ClassVar

import numpy as np

from vinci_cli.creativity import bank as classify
from vinci_cli.creativity import measures
from vinci_cli.creativity.bank import Classification
from vinci_cli.creativity.items import battery_starts, find_item
from vinci_cli.creativity.reward_judge import (
    OPTIONS_HELP,
    JudgeSpec,
    PrefixVerdicts,
    judge_many,
    judge_spec,
    reader,
)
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


def _shared_options(cls: type) -> type:
    """Adds the judge's options to the factory's option help (they are the same for all)."""
    cls.__init__.__doc__ = f"{cls.__init__.__doc__ or ''}\n\n{OPTIONS_HELP}"
    return cls


JUDGE_HELP = "judged by the recogniser (judge=bank with bank=DIR: a class-model bank)"
"""The tail of every description (``vinci rewards show`` lists each option in full)."""


@_shared_options
class Recognizable:
    """recognizable: the judge's probability margin for a target class (or the best)."""

    heavy = True  # loads the recogniser and the reference drawer: not built by the listing
    description = (
        "judge's margin p_target - max p_other in [-1, 1] (no target: 2*(p_best - "
        "p_strongest_other) - 1; the recogniser's \"none\" competes); " + JUDGE_HELP
    )

    def __init__(
        self,
        bank: str = "",
        target: str = "",
        judge: str = "auto",
        recogniser: str = "",
        beta: float | None = None,
        min_margin: float | None = None,
        max_nll: float | None = None,
        min_ink: float = MIN_INK,
    ) -> None:
        """``target``: the class to recognise ("" = whichever is best)."""
        self.min_ink = _check_min_ink(min_ink)
        self.reader = reader(judge_spec(judge, recogniser, bank, beta, min_margin, max_nll))
        self.target = self.reader.index(target) if target else None
        self.last_components: dict[str, float] = {}
        self.last_label: str | None = None

    def reset(self) -> None:
        self.reader.reset()

    def __call__(self, sketch: Any) -> float:
        s3, n_seed = _stroke3(sketch)
        self.last_label = None
        if measures.added_ink(s3, n_seed) < self.min_ink:
            return EMPTY
        v = self.reader.read(s3)
        value = 2.0 * v.margin - 1.0 if self.target is None else v.target_margin(self.target)
        self.last_components = v.components()
        self.last_label = v.label(self.reader.name)
        return float(value)


@_shared_options
class Novelty:
    """novelty: surprise under a reference model given the seed, gated by recognition."""

    heavy = True  # loads the recogniser and the reference drawer: not built by the listing
    description = (
        "tanh of the reference model's NLL/step of the rows after the seed, in std units of "
        "its own samples' NLL; -1 unless the judge recognises the sketch; " + JUDGE_HELP
    )

    def __init__(
        self,
        bank: str = "",
        reference: str = "default",
        spread: float = 2.0,
        judge: str = "auto",
        recogniser: str = "",
        beta: float | None = None,
        min_margin: float | None = None,
        max_nll: float | None = None,
        norm_samples: int = 16,
        min_ink: float = MIN_INK,
    ) -> None:
        """``reference``: the model whose surprise is novelty (a store name, path or
        MODEL:CLASS); ``spread``: standard deviations of the reference's own NLL that
        tanh maps to 0.76; ``norm_samples``: reference samples the NLL norms come from."""
        self.min_ink = _check_min_ink(min_ink)
        _check_spread(spread)
        self.reader = reader(judge_spec(judge, recogniser, bank, beta, min_margin, max_nll))
        self.surprise = _Surprise(reference, spread, norm_samples)
        self.last_components: dict[str, float] = {}
        self.last_label: str | None = None

    def reset(self) -> None:
        self.surprise.reset()
        self.reader.reset()

    def __call__(self, sketch: Any) -> float:
        s3, n_seed = _stroke3(sketch)
        self.last_label = None
        if measures.added_ink(s3, n_seed) < self.min_ink:
            return EMPTY
        novel, _ = self.surprise.score(s3, n_seed)
        v = self.reader.read(s3)
        self.last_components = {"surprise": novel, "margin": v.margin}
        self.last_label = v.label(self.reader.name)
        return novel if v.recognised else EMPTY


@_shared_options
class Creative:
    """creative: recognisable and novel at once (harmonic mean or product of the two)."""

    heavy = True  # loads the recogniser and the reference drawer: not built by the listing
    # The creative agent of docs/creativity.md (configs/creative.toml writes it out): DDPG
    # fine-tunes the embedded drawer, which it starts as (drawer state, head actor) and is
    # held near by two anchors; episodes start from the battery's figures and blank pages.
    preset: ClassVar[dict[str, dict[str, Any]]] = {
        "env": {"encoder": "drawer", "prior_weight": 0.05, "max_offset": 40.0,
                "max_strokes": 40, "reward_mode": "delta"},
        "ddpg": {"actor": "head", "anchor_weight": 3.0, "offset_l2": 0.0,
                 "noise_offset_sigma": 0.05},
        "train": {"actor_init": "default", "seed_shapes": battery_starts()},
    }
    description = (
        "2*H(r, n) - 1 with r the judge's margin (for target, if given) and n the "
        "novelty in [0, 1]; H the harmonic mean (rule=harmonic) or r*n (product); -1 unless "
        "recognised; " + JUDGE_HELP
    )

    def __init__(
        self,
        bank: str = "",
        target: str = "",
        reference: str = "default",
        rule: str = "harmonic",
        spread: float = 2.0,
        judge: str = "auto",
        recogniser: str = "",
        beta: float | None = None,
        min_margin: float | None = None,
        max_nll: float | None = None,
        norm_samples: int = 16,
        min_ink: float = MIN_INK,
    ) -> None:
        """``target``: the class to recognise ("" = whichever is best); ``reference``: the
        model whose surprise is novelty; ``rule``: harmonic or product; ``spread``:
        standard deviations of the reference's NLL that tanh maps to 0.76;
        ``norm_samples``: reference samples the NLL norms come from."""
        self.min_ink = _check_min_ink(min_ink)
        _check_spread(spread)
        combine(0.5, 0.0, rule)  # reject an unknown rule now, not at the first step
        self.rule = rule
        self.reader = reader(judge_spec(judge, recogniser, bank, beta, min_margin, max_nll))
        self.target = self.reader.index(target) if target else None
        self.surprise = _Surprise(reference, spread, norm_samples)
        self.last_components: dict[str, float] = {}
        self.last_label: str | None = None

    def reset(self) -> None:
        self.reader.reset()
        self.surprise.reset()

    def __call__(self, sketch: Any) -> float:
        s3, n_seed = _stroke3(sketch)
        self.last_label = None
        if measures.added_ink(s3, n_seed) < self.min_ink:
            return EMPTY
        v = self.reader.read(s3)
        r = v.recognisability(self.target)
        novel, _ = self.surprise.score(s3, n_seed)
        self.last_components = {"recognisability": r, "novelty": novel}
        self.last_label = v.label(self.reader.name)
        if not v.recognised:
            return EMPTY
        return combine(r, novel, self.rule)


@_shared_options
class Torrance:
    """torrance: the Torrance composite of one response to a battery item, squashed by tanh.

    A sketch without seed rows is scored as if it had been drawn after the item's figure.
    """

    heavy = True  # loads the recogniser and the reference drawer: not built by the listing
    description = (
        "tanh of the TTCT-style composite (mean z of fluency, flexibility, originality, "
        "surprise, elaboration, closure) of the sketch as a response to item, against a "
        "population the reference model draws on that item, both judged alike; " + JUDGE_HELP
    )

    def __init__(
        self,
        bank: str = "",
        item: str = "construction",
        reference: str = "default",
        population: int = 16,
        temperature: float = 1.0,
        judge: str = "auto",
        recogniser: str = "",
        beta: float | None = None,
        min_margin: float | None = None,
        max_nll: float | None = None,
        seed: int = 0,
        min_ink: float = MIN_INK,
    ) -> None:
        """``item``: the battery item the sketch responds to; ``reference``: the model
        that draws the population and scores surprise; ``population``: responses in the
        population; ``temperature``: the population's sampling temperature; ``seed``: the
        population's seed."""
        self.min_ink = _check_min_ink(min_ink)
        if population < 2:
            raise InputError(f"--reward-opt population={population}: must be at least 2")
        self.item = find_item(item)
        self.cfg = measures.ScoringConfig()
        spec = judge_spec(judge, recogniser, bank, beta, min_margin, max_nll)
        self.reader = reader(spec)
        self.surprise = classify.PrefixScorer(list(_reference_models(reference)))
        self.shares, self.norms = _population(item, reference, spec, population, temperature,
                                              seed)
        self.last_components: dict[str, float] = {}
        self.last_label: str | None = None

    def reset(self) -> None:
        self.reader.reset()
        self.surprise.reset()

    def __call__(self, sketch: Any) -> float:
        s3, n_seed = _stroke3(sketch)
        self.last_label = None
        if measures.added_ink(s3, n_seed) < self.min_ink:
            return EMPTY
        if n_seed == 0:
            # Drawn on a blank page (the trainer gave no seed): score it as drawn after the
            # item's figure, so that the test can still be the reward.
            s3, n_seed = concat(self.item.seed, s3), len(self.item.seed)
        final, prefixes = self.reader.judged(s3)
        ref_steps = self.surprise.steps(s3)
        m = _response_row(self.item, s3, n_seed, final, prefixes, ref_steps, self.cfg,
                          self.shares)
        if m["surprise"] is None:
            m["surprise"] = self.norms.low_surprise
        z = measures.composite([m], self.norms.norms)
        self.last_components = {k: float(v) for k, v in m.items() if v is not None}
        self.last_label = final.label if final.recognised else None
        return float(math.tanh(z)) if z is not None else EMPTY


class _PopNorms:
    def __init__(self, norms: Any, low_surprise: float | None) -> None:
        self.norms = norms
        self.low_surprise = low_surprise


def _response_row(item: Any, s3: np.ndarray, n_seed: int, final: Classification,
                  prefixes: PrefixVerdicts, ref_steps: Any, cfg: measures.ScoringConfig,
                  shares: dict[str, float]) -> dict:
    """One response's Torrance measures (a population of one subject: it is a new class);
    ``prefixes`` is asked only for a valid response (elaboration's first recognised
    prefix)."""
    valid = bool(measures.builds_on_seed(s3, n_seed, cfg).ok and final.recognised)
    first = None
    if valid:
        ends = measures.stroke_ends(s3, n_seed)
        for k, v in zip(ends, prefixes(ends), strict=True):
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
def _population(item_name: str, reference: str, spec: JudgeSpec, n: int, temperature: float,
                seed: int) -> tuple[dict[str, float], _PopNorms]:
    """Class shares and norms of ``n`` responses the reference model draws on the item."""
    item = find_item(item_name)
    cfg = measures.ScoringConfig()
    n_seed = len(item.seed)
    drawn = [as_stroke3(d) for d in
             _reference_sample(reference, n, temperature, seed, seed_strokes=item.seed)]
    judged = judge_many(spec, drawn, n_seed)
    per_model = classify.step_nlls_many(list(_reference_models(reference)), drawn)
    ref_steps = [[m[j] for m in per_model] for j in range(len(drawn))]
    shares = measures.class_shares([
        final.label for d, (final, _) in zip(drawn, judged, strict=True)
        if measures.builds_on_seed(d, n_seed, cfg).ok and final.recognised
    ])
    rows = [_response_row(item, d, n_seed, final, pre, ref_steps[j], cfg, shares)
            for j, (d, (final, pre)) in enumerate(zip(drawn, judged, strict=True))]
    filled = measures.fill_surprise(rows)
    known = [r["surprise"] for r in rows if r["surprise"] is not None]
    return shares, _PopNorms(measures.norms(filled), min(known) if known else None)
