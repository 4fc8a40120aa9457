"""The Gymnasium environment vinci/Sketch-v0 (tiny random Sketch-RNN, all fast)."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch

import vinci_cli  # noqa: F401  (registers vinci/Sketch-v0)
from vinci_cli.errors import InputError, ModelNotFoundError, NotBuiltError, PluginError
from vinci_cli.model.sketch_rnn import SketchRNN, SketchRNNConfig
from vinci_cli.rl.env import SketchEnv, SketchEnvConfig

DRAW = np.array([0.5, -1.0, 1.0, 0.0, 0.0], dtype=np.float32)  # p1: pen stays down
LIFT = np.array([0.2, 0.2, 0.0, 1.0, 0.0], dtype=np.float32)  # p2
END = np.array([0.9, 0.9, 0.0, 0.0, 1.0], dtype=np.float32)  # p3


@pytest.fixture(scope="module")
def model() -> SketchRNN:
    with torch.random.fork_rng():
        torch.manual_seed(0)
        cfg = SketchRNNConfig(
            enc_rnn_size=16, dec_rnn_size=16, z_size=8, num_mixture=2, scale_factor=8.0
        )
        return SketchRNN(cfg).eval()


def make(model, **kw) -> SketchEnv:
    return gym.make("vinci/Sketch-v0", model=model, **kw).unwrapped


def rollout(env, actions, seed=0, options=None):
    obs, _ = env.reset(seed=seed, options=options)
    out = [obs]
    rewards = []
    for a in actions:
        obs, r, te, tr, _ = env.step(a)
        out.append(obs)
        rewards.append(r)
        if te or tr:
            break
    return np.array(out), np.array(rewards)


@pytest.mark.parametrize("encoder", ["streaming", "bidirectional", "none"])
@pytest.mark.parametrize("observation", ["latent", "raster"])
def test_passes_gymnasium_and_sb3_env_checkers_without_warnings(model, encoder, observation):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = make(
        model, encoder=encoder, observation=observation, render_mode="rgb_array", max_strokes=30
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env)
        sb3_check_env(env)


def test_env_checkers_pass_with_snap_and_delta_rewards(model):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    for opts in ({"snap": True}, {"reward_mode": "delta"}):
        env = make(model, max_strokes=30, **opts)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(env)
            sb3_check_env(env)


def test_make_with_a_reward_name_and_the_spaces(model):
    env = gym.make("vinci/Sketch-v0", model=model, reward="pixels")
    assert env.action_space == gym.spaces.Box(-1, 1, (5,), np.float32)
    assert env.observation_space.shape == (8 + 5,)
    assert env.unwrapped.reward_fn.name == "pixels"
    obs, info = env.reset(seed=3)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    np.testing.assert_array_equal(obs[:8], 0.0)  # the empty sketch: the prior mean
    np.testing.assert_array_equal(obs[8:], [0, 0, 1, 0, 0])  # Sketch-RNN's start token
    assert info == {"strokes": 0, "n_seed": 0, "ink_pixels": 0}


def test_action_mapping_and_pen_semantics(model):
    env = make(None, encoder="none", max_offset=10.0)  # no model: obs offsets / max_offset
    env.reset(seed=0)
    np.testing.assert_allclose(env.action_to_stroke(DRAW), [5.0, -10.0, 1, 0, 0])
    np.testing.assert_allclose(env.action_to_stroke([3, -3, 0, 0.5, 0.4]), [10, -10, 0, 1, 0])
    obs, _, _, _, info = env.step(DRAW)  # first row: a move from the origin
    assert info["ink_pixels"] == 0
    np.testing.assert_allclose(obs, [0.5, -1.0, 1, 0, 0])  # previous stroke / obs_scale
    _, _, _, _, info = env.step(LIFT)  # drawn, because the last row left the pen down
    assert info["ink_pixels"] == 3 and info["strokes"] == 2
    _, _, _, _, info = env.step(DRAW)  # a move: the last row lifted the pen
    assert info["ink_pixels"] == 3
    np.testing.assert_allclose(env.sketch.strokes[:, :2], [[5, -10], [2, 2], [5, -10]])


def test_snap_rounds_offsets_so_flat_strokes_stay_on_one_row():
    env = make(None, encoder="none", max_offset=10.0, reward="black-pixels", snap=True)
    env.reset(seed=0)
    np.testing.assert_allclose(env.action_to_stroke([0.26, -0.04, 1, 0, 0]), [3, 0, 1, 0, 0])
    np.testing.assert_allclose(env.action_to_stroke([-0.26, 0.049, 1, 0, 0]), [-3, 0, 1, 0, 0])
    flat = np.array([1.0, 0.045, 1, 0, 0], np.float32)  # 10 px right, 0.45 px down each
    reward = None
    for _ in range(30):
        _, reward, _, _, _ = env.step(flat)
    assert env.sketch.bbox.height == 1  # one row: the residues were rounded away
    assert reward == 1.0
    loose = make(None, encoder="none", max_offset=10.0, reward="black-pixels")
    assert not loose.config.snap  # the default
    loose.reset(seed=0)
    for _ in range(30):
        _, loose_reward, _, _, _ = loose.step(flat)
    assert loose.sketch.bbox.height > 5 and loose_reward < 0.5  # 13.5 px of drift


def test_delta_rewards_telescope_to_the_final_score():
    rng = np.random.default_rng(3)
    actions = rng.uniform(-1, 1, (25, 5)).astype(np.float32)
    scores, deltas = [], []
    for mode, out in (("score", scores), ("delta", deltas)):
        env = make(None, encoder="none", reward="black-pixels", reward_mode=mode)
        assert env.config.reward_mode == mode
        env.reset(seed=0)
        for a in actions:
            _, r, _, _, info = env.step(a)
            out.append((r, info["score"]))
    assert [s for _, s in deltas] == [s for _, s in scores]  # same sketches, same scores
    assert [r for r, _ in scores] == [s for _, s in scores]
    # empty canvas scores -1: the returns telescope to final score - (-1)
    assert sum(r for r, _ in deltas) == pytest.approx(scores[-1][1] + 1.0, abs=1e-9)
    assert deltas[0][0] == pytest.approx(scores[0][1] + 1.0)
    with pytest.raises(InputError, match="reward_mode"):
        make(None, encoder="none", reward_mode="sum")


def test_reset_seed_makes_episodes_repeat(model):
    rng = np.random.default_rng(7)
    actions = rng.uniform(-1, 1, (40, 5)).astype(np.float32)
    a_obs, a_rew = rollout(make(model, reward="black-pixels"), actions, seed=5)
    env = make(model, reward="black-pixels")
    rollout(env, actions[::-1], seed=1)  # a different episode in between
    b_obs, b_rew = rollout(env, actions, seed=5)
    np.testing.assert_array_equal(a_obs, b_obs)
    np.testing.assert_array_equal(a_rew, b_rew)
    env.reset(seed=11)
    first = env.np_random.random()
    env.reset(seed=11)
    assert env.np_random.random() == first


def test_truncates_at_max_strokes_and_p3_is_a_lift_by_default(model):
    env = make(model, max_strokes=7)
    env.reset(seed=0)
    for t in range(7):
        _, _, terminated, truncated, info = env.step(END)
        assert not terminated and truncated == (t == 6)
    assert info["strokes"] == 7
    assert env.sketch.strokes[:, 3].all()  # p3 recorded as p2 (lift)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(DRAW)


def test_p3_terminates_with_end_action_pen_after_min_strokes(model):
    env = make(model, end_action="pen", min_strokes=2, max_strokes=50)
    env.reset(seed=0)
    for _ in range(2):
        assert env.step(END)[2] is False  # guarded: taken as a lift
    obs, _, terminated, truncated, info = env.step(END)
    assert terminated and not truncated and info["strokes"] == 3
    np.testing.assert_array_equal(env.sketch.strokes[-1], [0, 0, 0, 0, 1])  # no offset
    assert env.sketch.ended and obs[-1] == 1.0
    env0 = make(model, end_action="pen")
    env0.reset()
    assert env0.step(END)[2]


def test_seed_strokes_are_drawn_and_encoded(model):
    seed3 = np.array([[0, 0, 0], [30, 0, 0], [0, 30, 1]], dtype=np.float32)
    env = make(model, encoder="bidirectional", reward="black-pixels")
    obs, info = env.reset(seed=0, options={"seed_strokes": seed3})
    assert info["n_seed"] == 3 and info["ink_pixels"] == 61
    x5 = torch.tensor([[[0, 0, 1, 0, 0], [30 / 8, 0, 1, 0, 0], [0, 30 / 8, 0, 1, 0]]])
    with torch.no_grad():
        mu = model.encode(x5.float(), torch.tensor([3])).mu[0].numpy()
    np.testing.assert_allclose(obs[:8], mu, atol=1e-6)
    np.testing.assert_allclose(obs[8:], [0, 30 / 8, 0, 1, 0])  # the last seed row
    # the reward scores the whole sketch (seed included); the agent's strokes add to it
    _, reward, _, _, info = env.step(LIFT)
    assert reward == info["score"] == pytest.approx((2 * 61 - 31 * 31) / (31 * 31))
    delta = make(model, encoder="bidirectional", reward="black-pixels", reward_mode="delta")
    delta.reset(seed=0, options={"seed_strokes": seed3})
    assert delta.step(LIFT)[1] == 0.0  # a pen-up move: the score did not change from the seed's
    assert env.stroke3().shape == (4, 3)
    stream = make(model, encoder="streaming")
    obs_s, _ = stream.reset(seed=0, options={"seed_strokes": seed3})
    np.testing.assert_allclose(obs_s, obs, atol=1e-6)
    with pytest.raises(InputError, match="seed_strokes"):
        env.reset(options={"seed_strokes": np.zeros((3, 4))})
    with pytest.raises(InputError, match="unknown option"):
        env.reset(options={"seed": 1})


def test_streaming_is_exact_within_its_window_then_approximates(model):
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (30, 5)).astype(np.float32)
    exact, _ = rollout(make(model, encoder="bidirectional"), actions)
    stream, _ = rollout(make(model, encoder="streaming", stream_window=6, stream_head=4), actions)
    np.testing.assert_allclose(stream[:11], exact[:11], atol=1e-5)
    assert np.abs(stream[15:] - exact[15:]).max() > 1e-4  # beyond the window it differs
    np.testing.assert_array_equal(stream[:, -5:], exact[:, -5:])


def test_render_and_raster_observation(model):
    env = make(model, render_mode="rgb_array", observation="raster", raster_size=32)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (1, 32, 32) and obs.dtype == np.uint8 and (obs == 255).all()
    env.step(DRAW)
    obs, *_ = env.step(LIFT)
    assert (obs == 0).any()
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.shape[:2] == (3 + 50, 4 + 50)  # ink bbox 4 x 3 plus the 50-px border
    assert make(model).render() is None


@pytest.mark.parametrize("kind", [ModelNotFoundError, NotBuiltError])
def test_config_errors_and_missing_model(model, monkeypatch, kind):
    with pytest.raises(InputError, match="unknown option 'max_stroke'"):
        make(model, max_stroke=3)
    with pytest.raises(InputError, match="max_offset"):
        SketchEnvConfig(max_offset=0)
    with pytest.raises(InputError, match="unknown reward"):
        make(model, reward="no-such-reward")
    from vinci_cli.model import store

    def missing(spec, device="cpu"):
        raise kind(f"model {spec!r}: not found")

    monkeypatch.setattr(store, "load_model", missing)
    with pytest.raises(ModelNotFoundError, match="encoder='none'"):
        gym.make("vinci/Sketch-v0")
    decoder_only = SketchRNN(
        SketchRNNConfig(enc_rnn_size=8, dec_rnn_size=8, z_size=4, num_mixture=2, conditional=False)
    )
    with pytest.raises(InputError, match="no encoder"):
        make(decoder_only)
    assert make(None, encoder="none").observation_space.shape == (5,)


def test_reward_plugins_reset_components_and_errors(model):
    class Counting:
        def __init__(self):
            self.resets = 0
            self.last_components = {}

        def reset(self):
            self.resets += 1

        def __call__(self, sketch):
            self.last_components = {"ink": float(sketch.ink_pixels)}
            return 0.5

    fn = Counting()
    env = make(model, reward=lambda: fn)
    env.reset()
    env.reset()
    assert fn.resets == 2
    _, reward, _, _, info = env.step(DRAW)
    assert reward == info["score"] == 0.5 and info["reward_components"] == {"ink": 0.0}
    bad = make(model, reward=lambda sketch: float("nan"))
    bad.reset()
    with pytest.raises(PluginError, match="not a finite number"):
        bad.step(DRAW)
    # "delta" scores the reset sketch as its baseline, so the plugin fails at once
    with pytest.raises(PluginError, match="not a finite number"):
        make(model, reward=lambda sketch: float("nan"), reward_mode="delta").reset()


def test_sb3_td3_smoke_run(model):
    from stable_baselines3 import TD3

    env = make(model, max_strokes=40, reward="black-pixels")
    agent = TD3(
        "MlpPolicy",
        env,
        policy_kwargs={"net_arch": [16, 16]},
        learning_starts=100,
        buffer_size=1000,
        batch_size=32,
        seed=0,
        device="cpu",
    )
    agent.learn(total_timesteps=300)
    obs, _ = env.reset(seed=0)
    action, _ = agent.predict(obs, deterministic=True)
    assert env.action_space.contains(action.astype(np.float32))
    assert agent.num_timesteps == 300


@pytest.mark.parametrize("layer_norm", [False, True])
def test_encoder_steps_match_model_encode(model, layer_norm):
    if layer_norm:
        with torch.random.fork_rng():
            torch.manual_seed(1)
            cfg = SketchRNNConfig(
                enc_rnn_size=16, dec_rnn_size=16, z_size=8, num_mixture=2, enc_layer_norm=True
            )
            model = SketchRNN(cfg).eval()
    rows = np.random.default_rng(2).normal(size=(23, 5)).astype(np.float32)
    with torch.no_grad():
        want = model.encode(torch.from_numpy(rows)[None], torch.tensor([23])).mu[0].numpy()
    enc = make(model, encoder="bidirectional")._encoder
    np.testing.assert_allclose(enc.reset(rows), want, atol=1e-5)
    h, _ = enc.cells.run(enc.cells.project(torch.from_numpy(rows), 0), 0)
    h_both, _ = enc.cells.run_both(enc.cells.project(torch.from_numpy(rows), 0),
                                   enc.cells.project(torch.from_numpy(rows[::-1].copy()), 1))
    np.testing.assert_allclose(h.numpy(), h_both.numpy(), atol=1e-6)  # batched = one by one
    stream = make(model, encoder="streaming", stream_window=20, stream_head=3)._encoder
    np.testing.assert_allclose(stream.reset(rows), want, atol=1e-5)  # 23 rows: still exact


def test_make_with_the_embedded_default_model():
    from vinci_cli.model import store

    if not store.default_available():
        pytest.skip("the embedded default Sketch-RNN is not built into this checkout yet")
    env = gym.make("vinci/Sketch-v0", reward="black-pixels")
    z = env.unwrapped.model.config.z_size
    assert env.observation_space.shape == (z + 5,)
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        obs, reward, *_ = env.step(DRAW)
    assert env.observation_space.contains(obs) and -1.0 <= reward <= 1.0


def test_plugin_reward_with_options_and_components_in_the_env():
    env = make(None, encoder="none", reward="symmetry", reward_options={"axis": "vertical"})
    env.reset(seed=0, options={"seed_strokes": [[0, 0, 0], [10, 20, 0], [10, -20, 1]]})
    _, _, _, _, info = env.step(LIFT)  # a pen-up move keeps the symmetric V
    assert info["score"] == pytest.approx(1.0)
    assert set(info["reward_components"]) == {"vertical", "horizontal"}


def test_registered_with_the_papers_time_limit() -> None:
    spec = gym.spec("vinci/Sketch-v0")
    assert spec.max_episode_steps == 200 == SketchEnvConfig().max_strokes
    env = gym.make("vinci/Sketch-v0", encoder="none", max_episode_steps=7, max_strokes=7)
    env.reset(seed=0)
    steps, done = 0, False
    while not done:
        _, _, term, trunc, _ = env.step(np.zeros(5, np.float32))
        steps, done = steps + 1, term or trunc
    assert steps == 7
    env.close()


def test_docstring_follows_the_gymnasium_template() -> None:
    from vinci_cli.rl.env import SketchEnv

    doc = SketchEnv.__doc__ or ""
    for section in ("## Description", "## Action Space", "## Observation Space", "## Rewards",
                    "## Starting State", "## Episode End", "## Arguments"):
        assert section in doc, section
