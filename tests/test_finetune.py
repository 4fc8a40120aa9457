"""REINFORCE fine-tuning of the drawer (vinci_cli/rl/finetune.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from vinci_cli.errors import FieldError, InputError
from vinci_cli.model.sampling import sample
from vinci_cli.model.scoring import sketch_nll
from vinci_cli.model.store import load_model
from vinci_cli.rl.finetune import (
    FinetuneConfig,
    advantages,
    class_rarity_bonus,
    drawn_log_prob,
    finetune,
    scoped_rarity_bonus,
)
from vinci_cli.seeding import torch_generator
from vinci_cli.sketch.shapes import seed_spec


@pytest.fixture(scope="module")
def drawer():
    return load_model("default")


def test_log_prob_of_a_drawing_is_vinci_scores_likelihood(drawer):
    k = drawer.label_index("rain")
    s = sample(drawer, 1, labels=k, temperature=0.5, max_len=30, generator=torch_generator(1))[0]
    empty = np.zeros((0, 3), np.float32)
    z = torch.zeros(1, drawer.config.z_size)
    got = float(drawn_log_prob(drawer, [empty], [s], [True], z, torch.tensor([k])).detach())
    # vinci score: per-step NLL in pixels over n rows + the end token; offsets in pixels
    n = len(s)
    nll = float(sketch_nll([load_model("default:rain")], [s])[0, 0]) * (n + 1)
    want = -nll + 2 * n * math.log(drawer.config.scale_factor)
    assert got == pytest.approx(want, rel=1e-4)


def test_seed_rows_do_not_count(drawer):
    k = drawer.label_index("pool")
    s = sample(drawer, 1, labels=k, temperature=0.5, max_len=20, generator=torch_generator(2))[0]
    z = torch.zeros(1, drawer.config.z_size)
    lab = torch.tensor([k])
    whole = float(drawn_log_prob(drawer, [s[:0]], [s], [True], z, lab).detach())
    head = float(drawn_log_prob(drawer, [s[:0]], [s[:5]], [False], z, lab).detach())
    tail = float(drawn_log_prob(drawer, [s[:5]], [s[5:]], [True], z, lab).detach())
    assert whole == pytest.approx(head + tail, rel=1e-4)


def test_finetune_moves_the_weights_repeatably(drawer):
    cfg = FinetuneConfig(reward="black-pixels", steps=2, batch=4, max_len=8,
                         seed_shapes=("blank", "circle"), learning_rate=1e-3)
    a = finetune(drawer, cfg)
    b = finetune(drawer, cfg)
    w0 = drawer.decoder.output.weight.float()
    assert not torch.equal(a.decoder.output.weight, w0)  # it learnt something
    assert torch.equal(a.decoder.output.weight, b.decoder.output.weight)  # seeded
    assert torch.equal(drawer.decoder.output.weight.float(), w0)  # the input is untouched


def test_finetune_at_a_temperature_trains_the_tempered_density(drawer):
    k, n = drawer.label_index("rain"), 8
    z = torch.zeros(n, drawer.config.z_size)
    got = sample(drawer, n, labels=k, temperature=0.5, max_len=12, z=z.numpy(),
                 generator=torch_generator(1))
    empty = [np.zeros((0, 3), np.float32)] * n
    ended, lab = [len(s) < 12 for s in got], torch.tensor([k] * n)
    at1 = drawn_log_prob(drawer, empty, got, ended, z, lab).detach()
    at_half = drawn_log_prob(drawer, empty, got, ended, z, lab, 0.5).detach()
    assert float(at_half.mean()) > float(at1.mean())  # τ 0.5 drawings: likelier at τ 0.5
    cfg = FinetuneConfig(reward="black-pixels", steps=2, batch=4, max_len=8,
                         seed_shapes=("blank",), learning_rate=1e-3)
    cold = finetune(drawer, FinetuneConfig(**{**cfg.__dict__, "temperature": 0.5}))
    assert not torch.equal(cold.decoder.output.weight, finetune(drawer, cfg).decoder.output.weight)


def test_finetune_keeps_the_best_held_out_evaluation(drawer):
    from vinci_cli.rewards.registry import load_reward
    from vinci_cli.rl.finetune import _evaluate, _fit

    cfg = FinetuneConfig(reward="black-pixels", steps=4, batch=4, max_len=8,
                         seed_shapes=("blank",), learning_rate=3e-3, eval_every=2,
                         eval_shapes=("circle", "blank"), eval_samples=2)
    seen: dict[int, float] = {}
    tuned = finetune(drawer, cfg, lambda step, st: seen.update(
        {step: st["eval"]} if "eval" in st else {}))
    assert sorted(seen) == [2, 4]
    held = [seed_spec(s) for s in cfg.eval_shapes]
    reward = load_reward("black-pixels", {})
    start = _evaluate(drawer, reward, held, _fit(drawer, held), cfg, 24)
    scores = {0: start, **seen}
    best = max(scores, key=lambda k: (scores[k], -k))
    chosen = tuned.metadata["finetune_selected"]
    assert chosen["step"] == best
    assert _evaluate(tuned, reward, held, _fit(drawer, held), cfg, 24) == pytest.approx(
        scores[best], abs=1e-6)
    # without an evaluation the last update is returned and nothing is noted
    last = finetune(drawer, FinetuneConfig(**{**cfg.__dict__, "eval_every": 0}))
    assert "finetune_selected" not in last.metadata


def test_class_rarity_bonus_pays_for_rare_classes():
    # every class equally often: 0; one class only: -1; unrecognised: 0
    even, counts = class_rarity_bonus(["a", "b", "c", "d"], {}, 4, 0.9)
    assert np.allclose(even, 0.0) and counts == {"a": 1, "b": 1, "c": 1, "d": 1}
    only, _ = class_rarity_bonus(["a", "a", None], {}, 4, 0.9)
    assert list(only) == [-1.0, -1.0, 0.0]
    # a class rarer than 1/K of what was drawn earns more than a common one, capped at +1
    past = {"a": 90.0, "b": 10.0}
    bonus, new = class_rarity_bonus(["a", "b", "c"], past, 24, 0.5)
    assert new == {"a": 46.0, "b": 6.0, "c": 1.0}
    want = [math.log(53 / (24 * n)) / math.log(24) for n in (46, 6, 1)]
    assert list(bonus) == pytest.approx(want) and bonus[0] < bonus[1] < 0 < bonus[2] < 1
    capped, _ = class_rarity_bonus(["z"], {"a": 1000.0}, 24, 1.0)
    assert capped[0] == 1.0
    # decay 1 keeps every count, 0 forgets the past
    assert class_rarity_bonus(["a"], {"a": 2.0}, 4, 1.0)[1] == {"a": 3.0}
    assert class_rarity_bonus(["b"], {"a": 2.0}, 4, 0.0)[1] == {"a": 0.0, "b": 1.0}


def test_rarity_per_start_counts_each_start_apart():
    labels = ["rain", "rain", "rain", "pool"]
    # over all drawings rain is common; per start, start 0's one rain is its only class
    # and start 1's two rains are as common there as its pool
    one, c1 = scoped_rarity_bonus(labels, [None] * 4, {}, 24, 0.9)
    want, _ = class_rarity_bonus(labels, {}, 24, 0.9)
    assert np.array_equal(one, want) and set(c1) == {None}
    per, c2 = scoped_rarity_bonus(labels, [0, 1, 1, 1], {}, 24, 0.9)
    assert per[0] == -1.0  # the only class drawn from start 0
    assert per[1] == per[2] < per[3]  # start 1: rain twice, pool once
    assert c2 == {0: {"rain": 1.0}, 1: {"rain": 2.0, "pool": 1.0}}
    # a scope's counts decay only when it recurs
    _, c3 = scoped_rarity_bonus(["pool"], [1], c2, 24, 0.5)
    assert c3 == {0: {"rain": 1.0}, 1: {"rain": 1.0, "pool": 1.5}}


class _Labelled:
    """A reward that recognises every drawing as one of two classes by its ink's side."""

    def __init__(self) -> None:
        self.last_label: str | None = None

    def __call__(self, sketch) -> float:
        s3 = sketch.strokes
        self.last_label = "left" if float(s3[:, 0].sum()) < 0 else "right"
        return 0.0


def test_finetune_diversity_bonus_changes_the_update(drawer, monkeypatch):
    import vinci_cli.rl.finetune as ft
    from vinci_cli.rewards.registry import load_reward

    monkeypatch.setattr(ft, "load_reward", lambda name, opts: load_reward(_Labelled(), {}))
    base = dict(steps=2, batch=4, max_len=8, seed_shapes=("blank",), learning_rate=1e-3)
    seen: list[dict] = []
    plain = finetune(drawer, FinetuneConfig(**base))
    rare = finetune(drawer, FinetuneConfig(**base, diversity_weight=1.0),
                    lambda step, st: seen.append(st))
    # a constant reward teaches nothing but the anchor; the rarity bonus moves the weights
    assert not torch.equal(plain.decoder.output.weight, rare.decoder.output.weight)
    assert all(1 <= st["classes"] <= 2 and -1 <= st["rarity"] <= 1 for st in seen)
    # a reward that names no class is refused, naming the field
    monkeypatch.setattr(ft, "load_reward", lambda name, opts: load_reward("black-pixels", {}))
    with pytest.raises(FieldError, match=r"diversity_weight.*black-pixels"):
        finetune(drawer, FinetuneConfig(**base, reward="black-pixels", diversity_weight=1.0))


def test_advantages_reinforce_and_best_of_k():
    r = torch.tensor([0.2, -1.0, 0.5, 0.1])
    kl = torch.tensor([0.4, 0.0, -0.2, 0.2])
    yes = torch.ones(4, dtype=torch.bool)
    # K = 1: REINFORCE's centred R - beta*kl, every drawing counts
    adv, kept = advantages(r, kl, 0.5, 1, yes)
    want = (r - 0.5 * kl) - (r - 0.5 * kl).mean()
    assert torch.allclose(adv, want) and bool(kept.all())
    # K = 2: groups (0,1) and (2,3); their best (0 and 2) weigh K, the anchor is centred
    adv, kept = advantages(r, kl, 0.5, 2, yes)
    assert kept.tolist() == [True, False, True, False]
    anchor = -0.5 * kl
    assert torch.allclose(adv, 2 * kept.float() + anchor - anchor.mean())
    # with no anchor the update is the mean log-likelihood of the kept drawings
    logp = torch.tensor([-3.0, -5.0, -7.0, -11.0])
    adv0, _ = advantages(r, kl, 0.0, 2, yes)
    assert float((adv0 * logp).mean()) == pytest.approx((-3.0 - 7.0) / 2)
    # a group whose best the judge did not recognise keeps nothing
    _, kept = advantages(r, kl, 0.5, 2, torch.tensor([False, True, True, True]))
    assert kept.tolist() == [False, False, True, False]


class _Recorder:
    """A reward paying for ink to the right, remembering every drawing it scored."""

    def __init__(self) -> None:
        self.last_label: str | None = None
        self.seen: list[np.ndarray] = []

    def reset(self) -> None:
        self.last_label = None

    def __call__(self, sketch) -> float:
        self.seen.append(sketch.strokes.copy())
        self.last_label = "any"
        return float(sketch.strokes[:, 0].sum())


def test_finetune_with_candidates_learns_each_starts_best(drawer, monkeypatch):
    import vinci_cli.rl.finetune as ft
    from vinci_cli.rewards.registry import load_reward

    rec = _Recorder()
    monkeypatch.setattr(ft, "load_reward", lambda name, opts: load_reward(rec, {}))
    calls: list[tuple] = []

    def spy(model, *args):
        calls.append(args)
        return drawn_log_prob(model, *args)

    monkeypatch.setattr(ft, "drawn_log_prob", spy)
    # a small step: Adam's first step moves every one of ~1 M weights by about lr; for the
    # embedded drawer's sharp densities the second-order change outweighed the first-order
    # gain at 1e-4 and 1e-5, while the test is about the first-order direction
    cfg = FinetuneConfig(steps=1, batch=2, candidates=3, max_len=8, kl_weight=0.0,
                         seed_shapes=("blank", "circle"), learning_rate=1e-6,
                         temperature=0.5)
    seen: list[dict] = []
    tuned = finetune(drawer, cfg, lambda step, st: seen.append(st))
    assert len(rec.seen) == 6 and seen[0]["kept"] == 2  # 2 starts x 3 candidates, 2 kept
    score = [float(d[:, 0].sum()) for d in rec.seen]
    best = [int(np.argmax(score[i:i + 3])) + i for i in (0, 3)]
    assert seen[0]["kept_reward"] == pytest.approx(np.mean([score[i] for i in best]))
    views, news, ended, z, lab, tau = calls[0]
    assert all(len(v) == 0 for v in views[:3]) and all(len(v) > 0 for v in views[3:])
    before = drawn_log_prob(drawer.float(), views, news, ended, z, lab, tau).detach()
    after = drawn_log_prob(tuned, views, news, ended, z, lab, tau).detach()
    gain = after - before
    others = [i for i in range(6) if i not in best]
    # it learnt the chosen drawings, more than those it did not choose
    assert float(gain[best].mean()) > 0
    assert float(gain[best].mean()) > float(gain[others].mean())


@pytest.mark.parametrize("field,value", [("steps", 0), ("kl_weight", -1.0),
                                         ("learning_rate", 0.0), ("eval_every", -1),
                                         ("eval_shapes", ("egg@big",)),
                                         ("eval_samples", 0), ("eval_temperature", 0.0),
                                         ("diversity_weight", -0.5), ("temperature", 0.0),
                                         ("diversity_decay", 1.5), ("candidates", 0)])
def test_bad_settings_name_the_field(field, value):
    with pytest.raises((FieldError, InputError), match=field if field != "eval_shapes"
                       else "egg@big"):
        FinetuneConfig(**{field: value})
    if field == "eval_every":
        with pytest.raises(FieldError, match="eval_shapes"):
            FinetuneConfig(eval_every=2)


def test_cli_finetune_writes_a_model_that_draws(tmp_path, runner):
    from vinci_cli.cli import app

    out = tmp_path / "tuned"
    res = runner.invoke(app, ["finetune", "--reward", "black-pixels", "--steps", "1",
                              "--batch", "2", "--max-len", "4", "--seed-shape", "circle",
                              "--threads", "1", "-o", str(out)])
    assert res.exit_code == 0, res.stderr
    assert "fine-tuned default on black-pixels" in res.stdout
    tuned = load_model(str(out))
    assert tuned.config.classes == load_model("default").config.classes
    assert tuned.metadata["finetune"]["steps"] == 1
    res = runner.invoke(app, ["draw", "--model", f"{out}:sheep", "-o", str(tmp_path / "s.json"),
                              "--seed", "0"])
    assert res.exit_code == 0, res.stderr
    # a second run into the same folder is refused in one line
    res = runner.invoke(app, ["finetune", "--reward", "black-pixels", "--steps", "1",
                              "-o", str(out)])
    assert res.exit_code == 2
    assert "--output" in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_cli_finetune_with_candidates_records_them(tmp_path, runner):
    from vinci_cli.cli import app

    out = tmp_path / "distilled"
    res = runner.invoke(app, ["finetune", "--reward", "black-pixels", "--steps", "1",
                              "--batch", "1", "--candidates", "2", "--max-len", "4",
                              "--seed-shape", "circle", "--threads", "1", "-o", str(out)])
    assert res.exit_code == 0, res.stderr
    assert load_model(str(out)).metadata["finetune"]["candidates"] == 2
    res = runner.invoke(app, ["finetune", "--candidates", "0", "-o", str(tmp_path / "y")])
    assert res.exit_code == 2 and "--candidates" in res.stderr


def test_cli_finetune_bad_seed_shape_is_one_line(tmp_path, runner):
    from vinci_cli.cli import app

    res = runner.invoke(app, ["finetune", "--seed-shape", "egg@big", "-o", str(tmp_path / "x")])
    assert res.exit_code == 2
    assert "egg@big" in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_cli_finetune_with_battery_evaluates_on_form_a(tmp_path, runner):
    from vinci_cli.cli import app
    from vinci_cli.creativity.items import battery_starts

    out = tmp_path / "tuned"
    res = runner.invoke(app, ["finetune", "--reward", "black-pixels", "--steps", "2",
                              "--batch", "2", "--max-len", "3", "--battery", "--eval-every",
                              "1", "--threads", "1", "-o", str(out)])
    assert res.exit_code == 0, res.stderr
    assert "held-out reward" in res.stdout and "kept update" in res.stdout
    meta = load_model(str(out)).metadata
    assert tuple(meta["finetune"]["eval_shapes"]) == battery_starts("A")
    assert set(battery_starts("A")) != set(battery_starts("B"))
    assert meta["finetune_selected"]["step"] in (0, 1, 2)
    res = runner.invoke(app, ["finetune", "--eval-every", "2", "-o", str(tmp_path / "y")])
    assert res.exit_code == 2 and "eval_shapes" in res.stderr
