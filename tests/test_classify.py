"""The class-model bank: NLL maths, agreement with `vinci score`, prefixes, incremental."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from vinci_cli.creativity import bank as C
from vinci_cli.errors import InputError, ModelNotFoundError
from vinci_cli.sketch.shapes import seed_shape

CLASSES = ("sheep", "bird", "rabbit", "dog")


# ----------------------------------------------------------------------------- pure maths


def test_mixture_conditional_nll_is_bayes_over_the_classes() -> None:
    a = C.StepNLL(np.array([1.0, 2.0, 3.0]), np.array([9.0, 9.0, 9.0, 0.5]))
    b = C.StepNLL(np.array([4.0, 0.5, 0.5]), np.array([9.0, 9.0, 9.0, 1.0]))
    assert C.mixture_conditional_nll([a], 1) == pytest.approx(C.conditional_nll(a, 1))
    # p(cont | seed) = sum_c p(seed|c) p(cont|seed,c) / sum_c p(seed|c), seed = row 0.
    seed = np.array([math.exp(-1.0), math.exp(-4.0)])
    cont = np.array([math.exp(-(2.0 + 3.0 + 0.5)), math.exp(-(0.5 + 0.5 + 1.0))])
    want = -math.log((seed * cont).sum() / seed.sum()) / 3
    assert C.mixture_conditional_nll([a, b], 1) == pytest.approx(want)
    # Between the two classes' own figures, and nearer the class that explains the seed.
    mix = C.mixture_conditional_nll([a, b], 1)
    assert C.conditional_nll(b, 1) < mix < C.conditional_nll(a, 1)
    assert abs(mix - C.conditional_nll(a, 1)) < abs(mix - C.conditional_nll(b, 1))
    with pytest.raises(ValueError):
        C.mixture_conditional_nll([a, b], 4)



def test_prefix_conditional_and_all_prefix_nll() -> None:
    steps = C.StepNLL(np.array([1.0, 2.0, 3.0]), np.array([10.0, 20.0, 30.0, 0.5]))
    assert C.prefix_nll(steps) == pytest.approx((6.0 + 0.5) / 4)
    assert C.prefix_nll(steps, 0) == pytest.approx(10.0)
    assert C.prefix_nll(steps, 2) == pytest.approx((3.0 + 30.0) / 3)
    assert np.allclose(C.all_prefix_nll(steps), [C.prefix_nll(steps, k) for k in range(4)])
    assert C.conditional_nll(steps, 1) == pytest.approx((2.0 + 3.0 + 0.5) / 3)
    assert C.conditional_nll(steps, 0) == pytest.approx(C.prefix_nll(steps))
    with pytest.raises(ValueError):
        C.prefix_nll(steps, 4)


def test_probabilities_margin_and_target_margin() -> None:
    nll = np.array([2.0, 2.0 + math.log(3.0), 9.0])
    p = C.probabilities(nll, beta=1.0)
    assert p.sum() == pytest.approx(1.0)
    assert p[0] / p[1] == pytest.approx(3.0)
    assert C.margin(p) == pytest.approx(p[0] - p[1])
    assert C.target_margin(p, 0) == pytest.approx(p[0] - p[1])
    assert C.target_margin(p, 2) == pytest.approx(p[2] - p[0])
    assert C.target_margin(p, 2) < 0
    sharper = C.probabilities(nll, beta=5.0)
    assert C.margin(sharper) > C.margin(p)
    assert C.margin(np.array([1.0])) == 1.0
    cols = C.probabilities(np.stack([nll, nll[::-1]], axis=1), beta=1.0)
    assert cols.shape == (3, 2) and np.allclose(cols.sum(axis=0), 1.0)


def test_bank_config_and_specs(tmp_path: Path) -> None:
    with pytest.raises(InputError):
        C.BankConfig(beta=0)
    with pytest.raises(InputError):
        C.BankConfig(min_margin=1.5)
    with pytest.raises(InputError, match="max_nll"):
        C.BankConfig(max_nll=float("nan"))
    with pytest.raises(InputError, match=r"holds no \.gen\.json"):
        C.bank_specs(tmp_path)
    with pytest.raises(InputError, match="empty"):
        C.bank_specs(" ")
    assert C.bank_specs("a, b,,c") == ["a", "b", "c"]
    (tmp_path / "cat.gen.json").write_text("[]")
    (tmp_path / "notes.txt").write_text("x")
    assert C.bank_specs(tmp_path) == [str(tmp_path / "cat.gen.json")]
    with pytest.raises(ModelNotFoundError, match="--bank"):
        C.ClassBank.load("no-such-model,other")


# ----------------------------------------------------------------------------- real models


@pytest.fixture(scope="module")
def models() -> dict[str, torch.nn.Module]:
    from tests.conftest import SHARED_MODELS

    if not SHARED_MODELS.is_dir():
        pytest.skip(f"needs the shared Sketch-RNN models at {SHARED_MODELS} (absent here)")
    return dict(C.load_one(SHARED_MODELS / f"{c}.gen.json") for c in CLASSES)


@pytest.fixture(scope="module")
def samples(models) -> dict[str, list[np.ndarray]]:
    from vinci_cli.model.sampling import sample

    return {
        c: sample(m, 4, temperature=0.3, max_len=120, generator=torch.Generator().manual_seed(3))
        for c, m in models.items()
    }


@pytest.mark.shared
def test_load_one_names_the_class(models) -> None:
    assert sorted(models) == sorted(CLASSES)


@pytest.mark.shared
def test_bank_nll_is_the_vinci_score_definition(models, samples) -> None:
    from vinci_cli.model.scoring import sketch_nll

    bank = C.ClassBank(list(models.items()))
    sketches = [samples["sheep"][0], samples["bird"][1], seed_shape("circle")]
    ours = bank.nll(sketches)
    ref = sketch_nll(list(models.values()), sketches)
    assert ours.shape == (4, 3)
    np.testing.assert_allclose(ours, ref, rtol=1e-4)


@pytest.mark.shared
def test_models_own_samples_land_in_their_class(models, samples) -> None:
    bank = C.ClassBank(list(models.items()))
    flat = [(c, s) for c, ss in samples.items() for s in ss]
    verdicts = bank.classify([s for _, s in flat])
    hits = sum(v.label == c for (c, _), v in zip(flat, verdicts, strict=True))
    assert hits >= 0.75 * len(flat), [(c, v.label) for (c, _), v in zip(flat, verdicts,
                                                                          strict=True)]
    for v in verdicts:
        assert v.probs.sum() == pytest.approx(1.0)
        assert v.margin == pytest.approx(np.sort(v.probs)[-1] - np.sort(v.probs)[-2])
        assert v.recognised == (v.margin >= bank.config.min_margin)
    with pytest.raises(InputError, match="classes: sheep"):
        bank.index("cat")
    # An NLL ceiling: the same verdicts, but recognised only below it.
    capped = C.ClassBank(list(models.items()), C.BankConfig(max_nll=-100.0))
    v = capped.classify([flat[0][1]])[0]
    assert v.label == verdicts[0].label and v.margin == pytest.approx(verdicts[0].margin)
    assert not v.recognised
    loose = C.ClassBank(list(models.items()), C.BankConfig(max_nll=1e9))
    assert loose.classify([flat[0][1]])[0].recognised == verdicts[0].recognised


@pytest.mark.shared
def test_prefix_verdicts_match_scoring_the_prefix_itself(models, samples) -> None:
    from vinci_cli.model.scoring import sketch_nll

    bank = C.ClassBank(list(models.items()))
    s = samples["rabbit"][0]
    steps = [per_model[0] for per_model in bank.steps([s])]
    for k in (5, len(s) // 2, len(s)):
        direct = sketch_nll(list(models.values()), [s[:k]])[:, 0]
        via = np.array([C.prefix_nll(st, k) for st in steps])
        np.testing.assert_allclose(via, direct, rtol=1e-4)
        assert bank.prefix_verdicts(steps, [k])[0].label == bank.verdict(direct).label


@pytest.mark.shared
def test_conditional_nll_ignores_the_seed_rows(models) -> None:
    from vinci_cli.model.sampling import sample

    sheep = models["sheep"]
    seed = seed_shape("circle")
    resp = sample(sheep, 1, seed_strokes=seed, temperature=0.3, max_len=60,
                  generator=torch.Generator().manual_seed(1))[0]
    st = C.step_nlls(sheep, [resp])[0]
    n = len(seed)
    expected = (st.row[n:].sum() + st.end[-1]) / (len(resp) - n + 1)
    assert C.conditional_nll(st, n) == pytest.approx(expected)
    assert C.conditional_nll(st, n) != pytest.approx(C.prefix_nll(st))


@pytest.mark.shared
def test_incremental_scorer_matches_the_batch_pass_and_resets(models, samples) -> None:
    ms = list(models.values())
    inc = C.PrefixScorer(ms)
    s = samples["dog"][2]
    for k in range(1, len(s) + 1):
        got = inc.nll(s[:k])
    batch = C.ClassBank(list(models.items())).nll([s])[:, 0]
    np.testing.assert_allclose(got, batch, rtol=1e-4)
    # A different sketch (not an extension) restarts from the start token.
    other = samples["bird"][0]
    np.testing.assert_allclose(inc.nll(other[:10]),
                               C.ClassBank(list(models.items())).nll([other[:10]])[:, 0],
                               rtol=1e-4)
    inc.reset()
    np.testing.assert_allclose(inc.nll(s), batch, rtol=1e-4)
