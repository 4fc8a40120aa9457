"""The creativity rewards: their rules on hand-picked cases, and on real class models."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.conftest import SHARED_MODELS
from vinci_cli.creativity import rewards as CR
from vinci_cli.errors import InputError

BANK = ",".join(str(SHARED_MODELS / f"{c}.gen.json") for c in ("sheep", "bird", "rabbit"))
REF = str(SHARED_MODELS / "sheep.gen.json")
needs_models = pytest.mark.skipif(
    not SHARED_MODELS.is_dir(), reason=f"needs the shared models at {SHARED_MODELS}"
)


# ----------------------------------------------------------------------------- pure rules


def test_combine_on_hand_picked_cases() -> None:
    # (recognisability in [0, 1], novelty in [-1, 1])
    typical = (0.8, -0.5)  # clearly a sheep, but the most ordinary one
    unusual = (0.6, 0.6)  # still recognisable, and surprising
    scribble = (0.02, 1.0)  # very surprising, recognised by nothing
    blank = (0.0, -1.0)
    for rule in ("harmonic", "product"):
        c = {k: CR.combine(*v, rule=rule) for k, v in
             {"typical": typical, "unusual": unusual, "scribble": scribble,
              "blank": blank}.items()}
        assert c["unusual"] > c["typical"] > c["scribble"] > -1.0 - 1e-12
        assert c["blank"] == -1.0
        assert CR.combine(0.0, 1.0, rule) == -1.0  # unrecognisable earns nothing
        assert CR.combine(1.0, 1.0, rule) == 1.0
        assert all(-1.0 <= v <= 1.0 for v in c.values())
    # The harmonic mean punishes imbalance less harshly than the product at the low end,
    # and equals the plain value when both parts agree.
    assert CR.combine(0.5, 0.0, "harmonic") == pytest.approx(0.0)
    assert CR.combine(0.5, 0.0, "product") == pytest.approx(2 * 0.25 - 1)
    assert CR.combine(0.9, -0.8, "harmonic") == pytest.approx(2 * (2 * 0.9 * 0.1 / 1.0) - 1)
    with pytest.raises(InputError, match="rule"):
        CR.combine(0.5, 0.5, "mean")


def test_normalised_surprise_and_recognisability() -> None:
    assert CR.normalised_surprise(5.0, 5.0, 1.0, 3.0) == 0.0
    assert CR.normalised_surprise(8.0, 5.0, 1.0, 3.0) == pytest.approx(math.tanh(1.0))
    assert CR.normalised_surprise(2.0, 5.0, 1.0, 3.0) == pytest.approx(-math.tanh(1.0))
    assert CR.normalised_surprise(500.0, 5.0, 1.0, 3.0) == pytest.approx(1.0)
    assert CR.normalised_surprise(-500.0, 5.0, 1.0, 3.0) == pytest.approx(-1.0)
    assert CR.normalised_surprise(math.inf, 5.0, 1.0, 3.0) == 1.0
    p = np.array([0.7, 0.2, 0.1])
    assert CR.recognisability(p, None) == pytest.approx(0.5)
    assert CR.recognisability(p, 0) == pytest.approx(0.5)
    assert CR.recognisability(p, 2) == 0.0  # below the best: no credit, never negative


# ----------------------------------------------------------------------------- real models


@pytest.fixture(scope="module")
def drawings() -> dict[str, np.ndarray]:
    if not SHARED_MODELS.is_dir():
        pytest.skip(f"needs the shared models at {SHARED_MODELS}")
    import torch

    from vinci_cli.model import store
    from vinci_cli.model.sampling import sample
    from vinci_cli.sketch.shapes import seed_shape

    circle = seed_shape("circle")
    out = {"circle": circle}
    for name in ("sheep", "bird"):
        m = store.load_model(str(SHARED_MODELS / f"{name}.gen.json"))
        out[name] = sample(m, 1, seed_strokes=circle, temperature=0.25, max_len=80,
                           generator=torch.Generator().manual_seed(5))[0]
    rng = np.random.default_rng(0)
    steps = rng.normal(0, 25, size=(60, 2))
    lifts = (rng.random(60) < 0.3).astype(np.float32)
    out["scribble"] = np.concatenate([circle, np.column_stack([steps, lifts])]).astype(
        np.float32
    )
    return out


def _sketch(strokes: np.ndarray, n_seed: int):
    from vinci_cli.rewards import Sketch

    return Sketch.from_strokes(strokes, n_seed=n_seed)


def _load(name: str, **opts):
    from vinci_cli.rewards import load_reward

    return load_reward(name, {"bank": BANK, **opts})


@pytest.mark.shared
@needs_models
def test_recognizable_prefers_the_target_class(drawings) -> None:
    n = len(drawings["circle"])
    sheep = _load("recognizable", target="sheep")
    bird = _load("recognizable", target="bird")
    assert sheep(_sketch(drawings["sheep"], n)) > 0 > sheep(_sketch(drawings["bird"], n))
    assert bird(_sketch(drawings["bird"], n)) > bird(_sketch(drawings["sheep"], n))
    assert sheep(_sketch(drawings["circle"], n)) == CR.EMPTY  # nothing after the seed
    with pytest.raises(InputError, match="not in the bank"):
        _load("recognizable", target="cat")
    with pytest.raises(InputError, match="judge=bank needs --reward-opt bank"):
        from vinci_cli.rewards import load_reward

        load_reward("recognizable", {"judge": "bank"})  # without bank: the recogniser


@pytest.mark.shared
@needs_models
def test_pen_up_moves_earn_nothing(drawings) -> None:
    """A run of pen-up moves can look like a class to the bank; it is not a drawing."""
    circle = drawings["circle"]
    rng = np.random.default_rng(1)
    moves = np.column_stack([rng.normal(0, 10, (40, 2)), np.ones(40)]).astype(np.float32)
    hops = _sketch(np.concatenate([circle, moves]), len(circle))
    for name, opts in (("recognizable", {}), ("novelty", {"reference": REF, "norm_samples": 4}),
                       ("creative", {"reference": REF, "norm_samples": 4}),
                       ("torrance", {"reference": REF, "population": 4})):
        assert _load(name, **opts)(hops) == CR.EMPTY, name
    assert _load("recognizable", min_ink=0)(hops) > CR.EMPTY
    with pytest.raises(InputError, match="min_ink"):
        _load("recognizable", min_ink=-1)


@pytest.mark.shared
@needs_models
def test_rewards_are_incremental_and_match_a_fresh_instance(drawings) -> None:
    n = len(drawings["circle"])
    s = drawings["sheep"]
    live = _load("creative", reference=REF, norm_samples=4)
    for k in range(n + 1, len(s) + 1):
        stepwise = live(_sketch(s[:k], n))
    assert stepwise > CR.EMPTY
    fresh = _load("creative", reference=REF, norm_samples=4)
    assert stepwise == pytest.approx(fresh(_sketch(s, n)), abs=1e-6)
    # A new episode: reset, then a different sketch.
    live.reset()
    b = drawings["bird"]
    assert live(_sketch(b, n)) == pytest.approx(fresh(_sketch(b, n)), abs=1e-6)
    assert set(live.components) == {"recognisability", "novelty"}


@pytest.mark.shared
@needs_models
def test_novelty_is_gated_and_creative_ranks_the_hand_picked_drawings(drawings) -> None:
    n = len(drawings["circle"])
    novelty = _load("novelty", reference=REF, norm_samples=4)
    creative = _load("creative", reference=REF, norm_samples=4)
    scribble, sheep = _sketch(drawings["scribble"], n), _sketch(drawings["sheep"], n)
    assert novelty(scribble) == CR.EMPTY  # surprising but recognised as nothing
    comps = novelty.components
    assert comps["margin"] < 0.2 and comps["surprise"] > 0.5
    v = novelty(sheep)
    assert -1.0 <= v <= 1.0 and novelty.components["margin"] >= 0.2
    assert creative(scribble) == CR.EMPTY  # gated like novelty
    assert creative.components["novelty"] > 0.5
    typical = creative(sheep)  # a τ = 0.25 sheep: clearly a sheep, and most ordinary
    assert CR.EMPTY < typical < 0.0
    assert creative.components["novelty"] < 0.0


@pytest.mark.shared
@needs_models
def test_torrance_reward_scores_a_response_to_an_item(drawings) -> None:
    from vinci_cli.creativity.items import find_item

    egg = find_item("construction").seed
    reward = _load("torrance", reference=REF, population=4, item="construction")
    assert reward(_sketch(egg, len(egg))) == CR.EMPTY
    resp = np.concatenate([egg, drawings["sheep"][len(drawings["circle"]):]])
    v = reward(_sketch(resp, len(egg)))
    assert -1.0 < v < 1.0
    assert {"fluency", "originality", "elaboration"} <= set(reward.components)
    # A blank-page drawing is scored as drawn after the item's figure.
    blank_page = _sketch(drawings["sheep"][len(drawings["circle"]):], 0)
    assert reward(blank_page) == pytest.approx(v, abs=1e-6)
    with pytest.raises(InputError, match="unknown Torrance item"):
        _load("torrance", reference=REF, item="nope")


@pytest.mark.shared
@needs_models
def test_creative_reward_in_the_environment(drawings) -> None:
    import gymnasium

    env = gymnasium.make(
        "vinci/Sketch-v0", reward="creative", encoder="none", max_strokes=12,
        reward_options={"bank": BANK, "reference": REF, "norm_samples": 4},
    )
    try:
        env.reset(seed=0, options={"seed_strokes": drawings["circle"]})
        rng = np.random.default_rng(0)
        for _ in range(10):
            a = rng.uniform(-1, 1, size=env.action_space.shape).astype(np.float32)
            a[2:] = [1.0, -1.0, -1.0]  # keep drawing
            _, r, term, trunc, _ = env.step(a)
            assert -1.0 <= r <= 1.0
            if term or trunc:
                break
    finally:
        env.close()


# ----------------------------------------------------------------------------- the recogniser
# The default judge: the embedded recogniser and the embedded default model as the reference,
# so these run on a fresh install (no ../shared, no bank).

FAST = {"novelty": {"norm_samples": 4}, "creative": {"norm_samples": 4},
        "torrance": {"population": 4}}
ONE_CLASS = "default:rabbit"
"""A one-class reference (the default drawer's rabbit): one decoder for the surprise, not
the default drawer's mixture of 24, where a test is not about the reference."""


def _rec(name: str, **opts):
    from vinci_cli.rewards import load_reward

    return load_reward(name, {**FAST.get(name, {}), **opts})


def _pen_down(rows: np.ndarray) -> np.ndarray:
    return np.column_stack([rows, np.zeros(len(rows))]).astype(np.float32)


@pytest.fixture(scope="module")
def teacher() -> tuple[np.ndarray, str]:
    """A blank-page drawing of the default drawer's class that the recogniser recognises
    as that class (τ = 0.25, the first of a few seeded batches)."""
    from vinci_cli.creativity.judge import recogniser_verdict
    from vinci_cli.creativity.recogniser import load_recogniser
    from vinci_cli.model import store
    from vinci_cli.model.sampling import sample
    from vinci_cli.seeding import torch_generator

    rec, model = load_recogniser(), store.load_model("default")
    name = "rabbit"
    k = model.label_index(name)  # the drawer's index (the recogniser's may differ)
    for seed in range(3):
        drawn = sample(model, 8, labels=k, temperature=0.25, generator=torch_generator(seed))
        for d, row in zip(drawn, rec.probabilities(drawn), strict=True):
            v = recogniser_verdict(rec, row)
            if v.recognised and v.label == name:
                return d, name
    pytest.fail(f"no τ = 0.25 {name} of the default drawer is recognised in 24 tries")


def test_recogniser_is_the_default_judge_and_gives_little_ink_nothing(teacher) -> None:
    drawing, _ = teacher
    tick = _pen_down(np.array([[0.0, 0.0], [8.0, 4.0], [6.0, -3.0]]))  # < 30 px of ink
    for name in ("recognizable", "novelty", "creative", "torrance"):
        reward = _rec(name)
        assert reward(_sketch(np.zeros((0, 3), np.float32), 0)) == CR.EMPTY, name
        assert reward(_sketch(tick, 0)) == CR.EMPTY, name
        assert -1.0 <= reward(_sketch(drawing, 0)) <= 1.0, name
    # A recogniser folder, loaded as `vinci torrance --recogniser DIR` loads it.
    from vinci_cli.creativity.recogniser import ASSET_DIR

    same = _rec("recognizable", recogniser=str(ASSET_DIR), judge="recogniser")
    assert same(_sketch(drawing, 0)) == _rec("recognizable")(_sketch(drawing, 0))


def test_recogniser_recognizable_prefers_the_drawn_class(teacher) -> None:
    drawing, name = teacher
    own = _rec("recognizable", target=name)
    value = own(_sketch(drawing, 0))
    comps = own.components
    assert 0.0 < value <= 1.0  # recognised as the target: it beats every other output
    assert {"margin", "p_best", "p_none"} <= set(comps)
    for other in ("sheep", "bird", "trombone"):
        assert value > _rec("recognizable", target=other)(_sketch(drawing, 0)), other
    best = _rec("recognizable")
    assert best(_sketch(drawing, 0)) == pytest.approx(2 * best.components["margin"] - 1)
    with pytest.raises(InputError, match="target='cat': not a class of the recogniser"):
        _rec("recognizable", target="cat")


def test_rewards_name_the_class_they_recognised(teacher) -> None:
    """``last_label``: the judged class when recognised, None otherwise (what ``vinci
    finetune --diversity-weight`` counts)."""
    from vinci_cli.creativity.items import find_item
    from vinci_cli.creativity.judge import recogniser_verdict
    from vinci_cli.creativity.recogniser import load_recogniser

    drawing, name = teacher
    rec = load_recogniser()
    # torrance scores a blank-page drawing as drawn after its item's figure
    after = recogniser_verdict(rec, rec.probabilities(
        [np.concatenate([find_item("construction").seed, drawing])])[0])
    rng = np.random.default_rng(0)
    line = _pen_down(np.column_stack([rng.uniform(5, 15, 40), rng.normal(0, 1, 40)]))
    for reward_name in ("recognizable", "novelty", "creative", "torrance"):
        extra = {} if reward_name == "recognizable" else {"reference": ONE_CLASS}
        reward = _rec(reward_name, **extra)
        assert reward.reports_labels and reward.label is None, reward_name
        reward(_sketch(drawing, 0))
        want = name if reward_name != "torrance" else (after.label if after.recognised
                                                        else None)
        assert reward.label == want, reward_name
        reward.reset()
        reward(_sketch(line, 0))  # the long line: not recognised
        assert reward.label is None, reward_name
        reward(_sketch(drawing, 0))
        reward(_sketch(drawing[:1], 0))  # too little ink: nothing recognised
        assert reward.label is None, reward_name


def test_recogniser_gates_novelty_and_creative(teacher) -> None:
    """−1 unless recognised: the one long line that fooled the bank, and random scribbles
    whenever the recogniser says none of its classes."""
    from vinci_cli.creativity.judge import recogniser_verdict
    from vinci_cli.creativity.recogniser import load_recogniser

    rec = load_recogniser()
    novelty, creative = _rec("novelty", reference=ONE_CLASS), _rec("creative", reference=ONE_CLASS)
    rng = np.random.default_rng(0)
    line = _pen_down(np.column_stack([rng.uniform(5, 15, 40), rng.normal(0, 1, 40)]))
    assert novelty(_sketch(line, 0)) == CR.EMPTY and creative(_sketch(line, 0)) == CR.EMPTY
    rejected = 0
    for seed in range(8):
        scribble = _pen_down(np.random.default_rng(seed).normal(0, 25, (40, 2)))
        recognised = recogniser_verdict(rec, rec.probabilities([scribble])[0]).recognised
        v = novelty(_sketch(scribble, 0))
        if recognised:
            assert v == novelty.components["surprise"] and creative(_sketch(scribble, 0)) > -1
        else:
            rejected += 1
            assert v == CR.EMPTY and creative(_sketch(scribble, 0)) == CR.EMPTY, seed
            assert creative.components["novelty"] > 0.0  # surprising, and still gated
    assert rejected  # the rule was exercised
    drawing, name = teacher
    assert novelty(_sketch(drawing, 0)) > CR.EMPTY
    mine = _rec("creative", target=name, reference=ONE_CLASS)
    assert mine(_sketch(drawing, 0)) > CR.EMPTY and mine.components["recognisability"] > 0


def test_recogniser_torrance_is_incremental_and_blank_page_matches_the_item(teacher) -> None:
    from vinci_cli.creativity.items import find_item

    drawing, _ = teacher
    egg = find_item("construction").seed
    resp = np.concatenate([egg, drawing])
    live = _rec("torrance", item="construction", reference=ONE_CLASS)
    for k in range(len(egg) + 1, len(resp) + 1):
        stepwise = live(_sketch(resp[:k], len(egg)))
    fresh = _rec("torrance", item="construction", reference=ONE_CLASS)
    assert stepwise == pytest.approx(fresh(_sketch(resp, len(egg))), abs=1e-6)
    assert fresh(_sketch(drawing, 0)) == pytest.approx(stepwise, abs=1e-6)
    assert {"fluency", "originality", "elaboration"} <= set(live.components)
    live.reset()
    assert live(_sketch(resp, len(egg))) == pytest.approx(stepwise, abs=1e-6)


def test_judge_options_are_checked_in_one_line() -> None:
    cases = [
        ({"judge": "bank"}, "--reward-opt judge=bank needs --reward-opt bank"),
        ({"judge": "nope"}, "--reward-opt judge='nope': use auto, recogniser or bank"),
        ({"judge": "recogniser", "bank": "store"}, "--reward-opt bank goes with judge=bank"),
        ({"judge": "bank", "bank": "store", "recogniser": "x"},
         "--reward-opt recogniser goes with judge=recogniser"),
        ({"beta": 2.0}, "--reward-opt beta=2.0: applies to the bank judge only"),
        ({"min_margin": 0.1}, "--reward-opt min_margin=0.1"),
        ({"max_nll": 3.0}, "--reward-opt max_nll=3.0"),
    ]
    for name in ("recognizable", "novelty", "creative", "torrance"):
        for opts, message in cases:
            with pytest.raises(InputError) as err:
                _rec(name, **opts)
            assert message in str(err.value) and "\n" not in str(err.value), (name, opts)
