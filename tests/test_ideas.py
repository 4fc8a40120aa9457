"""The drawer's idea policy (vinci_cli/model/ideas.py) and learning it (vinci_cli/rl/ideas.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vinci_cli.errors import FieldError, ModelFormatError
from vinci_cli.model.classes import choose_labels, class_fits, fit_labels
from vinci_cli.model.ideas import (
    IDEAS_FILE,
    IdeaPolicy,
    idea_probs,
    load_ideas,
    sample_ideas,
    save_ideas,
)
from vinci_cli.model.sampling import decoder_view
from vinci_cli.model.store import load_model
from vinci_cli.rl.finetune import FinetuneConfig, finetune
from vinci_cli.rl.ideas import learn_ideas
from vinci_cli.sketch.shapes import seed_spec


@pytest.fixture(scope="module")
def drawer():
    return load_model("default")


def test_the_fit_prior_ranks_classes_as_fit_labels(drawer):
    egg, blank = seed_spec("egg@160"), seed_spec("blank")
    f = class_fits(drawer, [egg, blank])
    assert f.shape == (2, len(drawer.config.classes))
    assert int(np.argmax(f[0])) == fit_labels(drawer, decoder_view(egg))
    p = idea_probs(IdeaPolicy.fit_prior(f.shape[1]), f)
    assert np.allclose(p[0], np.exp(f[0]) / np.exp(f[0]).sum())
    assert np.allclose(p[1], 1 / f.shape[1])  # a blank page: every class alike
    # a sharper prior softmax(k f): the same ranking, more of it on the best fit
    sharp = idea_probs(IdeaPolicy.fit_prior(f.shape[1], 4.0), f)
    assert np.allclose(sharp[0], np.exp(4 * f[0]) / np.exp(4 * f[0]).sum())
    assert np.array_equal(np.argsort(sharp[0]), np.argsort(p[0]))
    assert sharp[0].max() > p[0].max() and np.allclose(sharp[1], 1 / f.shape[1])


def test_sample_ideas_inverts_the_cdf():
    c = 4
    pol = IdeaPolicy(np.log(np.array([0.1, 0.2, 0.3, 0.4], np.float32)),
                     np.zeros((c, c), np.float32))
    f = np.zeros((1, c))
    u = np.random.default_rng(0).random(20000)
    got = np.bincount(sample_ideas(pol, np.repeat(f, len(u), 0), u), minlength=c) / len(u)
    assert np.allclose(got, [0.1, 0.2, 0.3, 0.4], atol=0.01)
    # the same uniforms give the same classes (common random numbers)
    assert sample_ideas(pol, f, [0.05]) == [0] and sample_ideas(pol, f, [0.95]) == [3]
    # the fit-to-class map moves the choice with the seed's fits
    w = np.zeros((c, c), np.float32)
    w[2, 0] = 50.0  # "fits class 0 well" -> draw class 2
    mapped = IdeaPolicy(np.zeros(c, np.float32), w)
    assert sample_ideas(mapped, np.array([[1.0, 0.0, 0.0, 0.0]]), [0.5]) == [2]


def test_ideas_round_trip_and_bad_files(tmp_path, drawer):
    c = len(drawer.config.classes)
    pol = IdeaPolicy(np.arange(c, dtype=np.float32), np.eye(c, dtype=np.float32))
    save_ideas(tmp_path, pol)
    back = load_ideas(tmp_path, c)
    assert back is not None and np.array_equal(back.bias, pol.bias)
    assert np.array_equal(back.weight, pol.weight)
    with pytest.raises(ModelFormatError, match=IDEAS_FILE):
        load_ideas(tmp_path, c + 1)
    (tmp_path / IDEAS_FILE).write_bytes(b"not safetensors")
    with pytest.raises(ModelFormatError, match=IDEAS_FILE):
        load_ideas(tmp_path, c)
    assert load_ideas(tmp_path / "none", c) is None
    with pytest.raises(ValueError):
        IdeaPolicy(np.zeros(3, np.float32), np.zeros((2, 2), np.float32))


def test_a_model_with_ideas_draws_its_ideas(tmp_path, drawer):
    import copy

    c = len(drawer.config.classes)
    k = drawer.label_index("pool")
    bias = np.full(c, -30.0, np.float32)
    bias[k] = 30.0
    m = copy.deepcopy(drawer)
    m.ideas = IdeaPolicy(bias, np.zeros((c, c), np.float32))
    rng = np.random.default_rng(0)
    assert choose_labels(m, seed_spec("circle"), 5, rng) == [k] * 5
    assert choose_labels(m, seed_spec("blank"), 3, rng) == [k] * 3
    # without ideas: the fitted class for a seed, as before
    fitted = fit_labels(drawer, decoder_view(seed_spec("circle")))
    assert choose_labels(drawer, seed_spec("circle"), 2, rng) == [fitted] * 2
    # saved with the model, and a save without ideas removes a stale file
    m.save(tmp_path / "m")
    assert (tmp_path / "m" / IDEAS_FILE).is_file()
    assert load_model(str(tmp_path / "m")).ideas is not None
    drawer.save(tmp_path / "m")
    assert not (tmp_path / "m" / IDEAS_FILE).exists()


class _PaysForPool:
    """A reward that pays 1 for a drawing whose first new row is the marker of class ``k``."""

    def __init__(self, k: int) -> None:
        self.k = k
        self.last_label: str | None = None

    def reset(self) -> None:
        self.last_label = None

    def __call__(self, sketch) -> float:
        s3 = sketch.strokes
        got = round(float(s3[sketch.n_seed, 0]))
        self.last_label = str(got)
        return 1.0 if got == self.k else 0.0


def _marked(model, n, seed_strokes, labels, **kw):
    """A stand-in drawer: each drawing is its seed plus one row whose dx is its class."""
    return [np.concatenate([np.asarray(s, np.float32).reshape(-1, 3),
                            np.array([[float(c), 0.0, 0.0]], np.float32)])
            for s, c in zip(seed_strokes, labels, strict=True)]


def test_learning_ideas_moves_the_choice_to_what_pays(drawer, monkeypatch):
    import vinci_cli.rl.ideas as ri
    from vinci_cli.rewards.registry import load_reward

    k = drawer.label_index("pool")
    monkeypatch.setattr(ri, "load_reward", lambda name, opts: load_reward(_PaysForPool(k), {}))
    monkeypatch.setattr(ri, "sample", _marked)
    base = dict(learn="ideas", steps=30, batch=16, seed_shapes=("blank", "circle"),
                ideas_learning_rate=0.2)
    seen: list[dict] = []
    tuned = learn_ideas(drawer, FinetuneConfig(**base, kl_weight=0.0),
                     lambda step, st: seen.append(st))
    f = class_fits(drawer, [seed_spec("blank"), seed_spec("circle")])
    p = idea_probs(tuned.ideas, f)
    assert (p[:, k] > 0.5).all()  # from 1/24 (blank) to most of the mass
    assert seen[-1]["reward"] > seen[0]["reward"]
    assert torch.equal(tuned.decoder.output.weight, drawer.decoder.output.weight.float())
    # seeded: the same run learns the same policy
    again = learn_ideas(drawer, FinetuneConfig(**base, kl_weight=0.0))
    assert np.array_equal(again.ideas.bias, tuned.ideas.bias)
    # a strong KL anchor keeps it near the fit prior
    held = learn_ideas(drawer, FinetuneConfig(**base, kl_weight=50.0))
    with pytest.raises(FieldError, match="learn"):  # the drawer's trainer refuses ideas
        finetune(drawer, FinetuneConfig(**base))
    assert (idea_probs(held.ideas, f)[:, k] < p[:, k]).all()
    assert idea_probs(held.ideas, f)[0, k] < 0.2
    # a sharper anchor: the policy starts at softmax(k f) and a strong KL holds it there
    # (over the whole run: Adam's first steps are lr-sized whatever the gradient, so within
    # a few steps the anchor can still be swinging back)
    sharp = learn_ideas(drawer, FinetuneConfig(**base, kl_weight=50.0, fit_sharpness=4.0))
    want = idea_probs(IdeaPolicy.fit_prior(f.shape[1], 4.0), f)[1]
    got = idea_probs(sharp.ideas, f)[1]
    assert np.abs(got - want).max() < 0.06
    free = learn_ideas(drawer, FinetuneConfig(**base, kl_weight=0.0, fit_sharpness=4.0))
    assert idea_probs(free.ideas, f)[1, k] > 0.5 > got[k]  # unanchored, the reward takes it
    assert np.abs(got - idea_probs(held.ideas, f)[1]).max() > 0.1  # not the k = 1 prior


def test_guided_ideas_draw_each_class_at_its_own_weight(drawer, monkeypatch):
    import vinci_cli.rl.finetune as rf
    import vinci_cli.rl.ideas as ri
    from vinci_cli.model.classes import DEFAULT_GUIDANCE, class_guidance

    seen: list[dict] = []

    def spy(model, n, seed_strokes, labels, **kw):
        seen.append({"labels": list(labels), **kw})
        return _marked(model, n, seed_strokes, labels)

    monkeypatch.setattr(ri, "sample", spy)
    monkeypatch.setattr(rf, "sample", spy)  # the evaluation's
    base = dict(learn="ideas", reward="black-pixels", steps=2, batch=4,
                seed_shapes=("blank", "circle"), eval_every=1, eval_shapes=("circle",),
                eval_samples=2)
    learn_ideas(drawer, FinetuneConfig(**base, guided=True))
    assert len(seen) == 2 + 3  # two updates, three evaluations (before, after each)
    for call in seen:
        assert call["guide"] is not None and not call["guide"].config.classes
        assert call["guidance"] == class_guidance(drawer, call["labels"], DEFAULT_GUIDANCE)
    assert len({w for call in seen for w in call["guidance"]}) > 1  # per class, not one w
    seen.clear()
    learn_ideas(drawer, FinetuneConfig(**base))
    assert all(call["guide"] is None and call["guidance"] == 0.0 for call in seen)
    with pytest.raises(FieldError, match="guided"):
        FinetuneConfig(guided=True)  # learn = drawer trains the unguided density


@pytest.mark.parametrize("given,field", [({"learn": "brain"}, "learn"),
                                         ({"learn": "ideas", "candidates": 4}, "candidates"),
                                         ({"ideas_learning_rate": 0.0}, "ideas_learning_rate"),
                                         ({"fit_sharpness": -1.0}, "fit_sharpness")])
def test_bad_idea_settings_name_the_field(given, field):
    with pytest.raises(FieldError, match=field):
        FinetuneConfig(**given)


def test_cli_learns_ideas_into_a_model_that_draws(tmp_path, runner):
    from vinci_cli.cli import app

    out = tmp_path / "ideas"
    res = runner.invoke(app, ["finetune", "--learn", "ideas", "--reward", "black-pixels",
                              "--steps", "1", "--batch", "2", "--max-len", "4",
                              "--seed-shape", "circle", "--threads", "1", "-o", str(out)])
    assert res.exit_code == 0, res.stderr
    assert (out / IDEAS_FILE).is_file()
    assert load_model(str(out)).metadata["finetune"]["learn"] == "ideas"
    res = runner.invoke(app, ["draw", "--model", str(out), "--seed-shape", "circle",
                              "--max-len", "6", "-o", str(tmp_path / "d.json"), "--seed", "0"])
    assert res.exit_code == 0, res.stderr
    res = runner.invoke(app, ["finetune", "--learn", "ideas", "--guided", "--reward",
                              "black-pixels", "--steps", "1", "--batch", "2", "--max-len", "4",
                              "--seed-shape", "circle", "--threads", "1", "-o",
                              str(tmp_path / "guided")])
    assert res.exit_code == 0, res.stderr
    assert load_model(str(tmp_path / "guided")).metadata["finetune"]["guided"] is True
    res = runner.invoke(app, ["finetune", "--learn", "brain", "-o", str(tmp_path / "x")])
    assert res.exit_code == 2 and "learn" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_cli_finetune_reads_a_config_file(tmp_path, runner):
    from vinci_cli.cli import app

    cfg = tmp_path / "ideas.toml"
    cfg.write_text('[finetune]\nlearn = "ideas"\nreward = "black-pixels"\nsteps = 3\n'
                   'batch = 2\nmax_len = 4\nseed_shapes = ["circle"]\n')
    out = tmp_path / "m"
    res = runner.invoke(app, ["finetune", "--config", str(cfg), "--steps", "1",
                              "--threads", "1", "-o", str(out)])
    assert res.exit_code == 0, res.stderr
    meta = load_model(str(out)).metadata["finetune"]
    # the file's settings, the option over the file's steps
    assert meta["learn"] == "ideas" and meta["steps"] == 1 and meta["batch"] == 2
    assert meta["seed_shapes"] == ["circle"] and meta["reward"] == "black-pixels"
    for text, named in [("[finetune]\nstepz = 3\n", "stepz"),
                        ("[finetune]\nsteps = \"many\"\n", "steps"),
                        ("[train]\nsteps = 3\n", "train"),
                        ("[finetune]\nlearn = \"brain\"\n", "learn")]:
        cfg.write_text(text)
        res = runner.invoke(app, ["finetune", "--config", str(cfg), "-o", str(tmp_path / "y")])
        assert res.exit_code == 2, (text, res.stderr)
        assert named in res.stderr and str(cfg) in res.stderr
        assert len(res.stderr.strip().splitlines()) == 1


def test_the_shipped_ideas_config_is_valid():
    from pathlib import Path

    from vinci_cli.cli.finetune import _config

    root = Path(__file__).resolve().parents[1]
    cfg = _config(root / "configs" / "creative-ideas.toml", {})
    assert cfg.learn == "ideas" and cfg.reward == "creative" and cfg.eval_every == 5
    assert cfg.diversity_per_start and cfg.kl_weight == 0.2 and cfg.guided
    assert len(cfg.seed_shapes) == 12 and "circle@160" in cfg.seed_shapes
