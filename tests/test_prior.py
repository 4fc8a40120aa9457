"""The prior anchor: ``c · log p_prior(stroke | strokes so far)`` added to each step's reward."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vinci_cli.errors import FieldError
from vinci_cli.model.classes import all_classes
from vinci_cli.model.prior import StrokePrior
from vinci_cli.model.sampling import sample
from vinci_cli.model.scoring import sketch_nll
from vinci_cli.model.store import load_model
from vinci_cli.rl.env import SketchEnv
from vinci_cli.seeding import torch_generator

MAX_OFFSET = 12.5


@pytest.fixture(scope="module")
def drawer():
    return load_model("default")


@pytest.fixture(scope="module")
def sketch(drawer):
    """A drawer's sheep with its offsets inside the env's action range (whole pixels, so the
    env's action → pixel mapping reproduces them exactly)."""
    s = sample(drawer, 1, labels=drawer.label_index("sheep"), temperature=0.5,
               generator=torch_generator(3))[0]
    s = s[:30].copy()
    s[:, 0:2] = np.clip(np.round(s[:, 0:2]), -MAX_OFFSET, MAX_OFFSET)
    return s


def _play(env: SketchEnv, s3: np.ndarray) -> tuple[list[float], list[dict]]:
    env.reset(seed=0)
    rewards, infos = [], []
    for dx, dy, lift in s3:
        action = np.array([dx / MAX_OFFSET, dy / MAX_OFFSET, 1.0 - lift, lift, -1.0],
                          dtype=np.float32)
        _, r, _, _, info = env.step(action)
        rewards.append(float(r))
        infos.append(info)
    return rewards, infos


def test_bonus_is_the_per_step_log_likelihood_of_vinci_score(drawer, sketch):
    sheep = load_model("default:sheep")
    env = SketchEnv(config=None, reward="pixels", prior="default:sheep", prior_weight=1.0,
                    max_strokes=len(sketch), max_offset=MAX_OFFSET, encoder="none",
                    prior_floor=-1e6)
    _, infos = _play(env, sketch)
    total = sum(i["prior_log_prob"] for i in infos) + env.prior.end_log_prob()
    # vinci score: the per-step NLL over the n rows and the end token
    want = -float(sketch_nll([sheep], [sketch])[0, 0]) * (len(sketch) + 1)
    assert total == pytest.approx(want, rel=1e-4)


def test_class_mixture_prior_is_the_mean_of_the_class_likelihoods(drawer, sketch):
    prior = StrokePrior(drawer)
    total = sum(prior.log_prob(row) for row in sketch) + prior.end_log_prob()
    per_class = -sketch_nll(all_classes(drawer), [sketch])[:, 0] * (len(sketch) + 1)
    top = per_class.max()
    want = top + math.log(np.exp(per_class - top).mean())
    assert total == pytest.approx(want, rel=1e-4)
    # the sheep's rows favour the sheep class once read
    assert int(np.argmax(prior._log_w)) in np.argsort(-per_class)[:3]


def test_reward_adds_the_weighted_floored_bonus(sketch):
    base = SketchEnv(reward="pixels", max_strokes=len(sketch), encoder="none")
    anchored = SketchEnv(reward="pixels", max_strokes=len(sketch), encoder="none",
                         prior_weight=0.5, prior_floor=-9.0)
    r0, _ = _play(base, sketch)
    r1, infos = _play(anchored, sketch)
    for a, b, info in zip(r0, r1, infos, strict=True):
        assert b == pytest.approx(a + 0.5 * max(info["prior_log_prob"], -9.0), abs=1e-9)


def test_seed_is_read_by_the_prior_and_earns_nothing(drawer):
    from vinci_cli.model.sampling import decoder_view
    from vinci_cli.sketch.shapes import seed_shape

    seed = seed_shape("circle")
    env = SketchEnv(reward="pixels", max_strokes=3, encoder="none", prior_weight=1.0)
    env.reset(seed=0, options={"seed_strokes": seed})
    _, _, _, _, info = env.step(np.array([0.5, 0.2, 1.0, -1.0, -1.0], np.float32))
    fresh = StrokePrior(drawer)
    fresh.reset(decoder_view(seed))
    assert info["prior_log_prob"] == pytest.approx(fresh.log_prob((6.25, 2.5, 0.0)), rel=1e-6)


@pytest.mark.parametrize("field,value", [("prior_weight", -1.0), ("prior_weight", math.inf),
                                         ("prior_floor", 1.0), ("prior_floor", math.nan)])
def test_bad_prior_settings_name_the_field(field, value):
    with pytest.raises(FieldError, match=field):
        SketchEnv(reward="pixels", encoder="none", **{field: value})


def test_no_prior_by_default():
    env = SketchEnv(reward="pixels", encoder="none")
    assert env.prior is None
    env.reset(seed=0)
    *_, info = env.step(np.zeros(5, np.float32))
    assert "prior_log_prob" not in info


# ----------------------------------------------------------------- the drawer as the actor


def test_drawer_encoder_env_passes_check_env():
    from gymnasium.utils.env_checker import check_env

    env = SketchEnv(reward="pixels", encoder="drawer", max_strokes=5)
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=1)
    assert obs.shape == (load_model("default").config.dec_rnn_size + 5,) and "class" in info


def test_head_actor_starts_as_the_drawers_greedy_stroke(drawer):
    import torch

    from vinci_cli.model.mixture import split_output
    from vinci_cli.rl.ddpg import DDPGAgent, DDPGConfig

    env = SketchEnv(reward="pixels", encoder="drawer", max_strokes=5, max_offset=40.0)
    obs, info = env.reset(seed=2)
    agent = DDPGAgent(obs.shape[0], DDPGConfig(actor="head",
                                               dec_rnn_size=drawer.config.dec_rnn_size,
                                               anchor_weight=1.0), seed=0)
    agent.init_actor_from(drawer, 40.0)
    action = agent.act(obs)
    # the drawer's own next-stroke distribution after the start token, for the same class
    model = load_model(f"default:{info['class']}")
    with torch.no_grad():
        z = torch.zeros(1, model.config.z_size)
        state = model.initial_state(z, 1)
        y, _ = model.step_raw(torch.tensor([[0.0, 0.0, 1.0, 0.0, 0.0]]), state, z)
        p = split_output(y, 20)
        j = int(p.pi_logits.argmax())
        k = model.config.scale_factor / 40.0
        want = np.tanh(k * np.array([float(p.mu_x[0, j]), float(p.mu_y[0, j])]))
    assert np.allclose(action[:2], want, atol=1e-4)
    # anchored at the start: the anchor term is zero before any update
    batch_obs = torch.as_tensor(obs[None])
    assert torch.allclose(agent.actor(batch_obs), agent.actor_anchor(batch_obs))


def test_head_actor_needs_a_decoder_state_observation():
    from vinci_cli.errors import InputError
    from vinci_cli.rl.ddpg import DDPGAgent, DDPGConfig

    with pytest.raises(InputError, match="encoder='drawer'"):
        DDPGAgent(64 + 5, DDPGConfig(actor="head", dec_rnn_size=32), seed=0)
