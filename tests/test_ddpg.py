"""DDPG pieces: update math, replay buffer, noise, networks, actor init from a Sketch-RNN."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vinci_cli.errors import InputError
from vinci_cli.rl.ddpg import (
    Actor,
    Critic,
    DDPGAgent,
    DDPGConfig,
    init_actor_from_sketch_rnn,
    matmul_flops_per_update,
    td_target,
)
from vinci_cli.rl.noise import GaussianNoise, OUNoise
from vinci_cli.rl.replay import Batch, ReplayBuffer

TINY = DDPGConfig(dec_rnn_size=16, num_mixture=3)
BATCH = 8
OBS = 12  # z of 7 ⊕ stroke of 5


def _fill(buf: ReplayBuffer, n: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(n):
        buf.add(rng.standard_normal(OBS), rng.uniform(-1, 1, 5), rng.random(),
                rng.standard_normal(OBS), bool(rng.random() < 0.1))


def test_td_target_masks_terminal_transitions() -> None:
    r = torch.tensor([1.0, 0.5])
    done = torch.tensor([0.0, 1.0])
    q = torch.tensor([2.0, 100.0])
    y = td_target(r, done, q, 0.9)
    assert torch.allclose(y, torch.tensor([1.0 + 0.9 * 2.0, 0.5]))


def test_update_matches_a_hand_computed_critic_step() -> None:
    """One update: the critic moves along −∇(y − Q)² with y from the *target* networks."""
    cfg = DDPGConfig(dec_rnn_size=8, num_mixture=2, grad_clip=None,
                     critic_lr=1e-3, actor_lr=1e-3, tau=0.5)
    agent = DDPGAgent(OBS, cfg, seed=3)
    g = torch.Generator().manual_seed(0)
    batch = Batch(torch.randn(4, OBS, generator=g), torch.rand(4, 5, generator=g) * 2 - 1,
                  torch.rand(4, generator=g), torch.randn(4, OBS, generator=g),
                  torch.tensor([0.0, 1.0, 0.0, 0.0]))
    critic = Critic(agent.z_size, cfg, torch.Generator().manual_seed(9))
    critic.load_state_dict(agent.critic.state_dict())
    with torch.no_grad():
        y = batch.reward + cfg.gamma * (1 - batch.done) * agent.critic_target(
            batch.next_obs, agent.actor_target(batch.next_obs))
    loss = ((critic(batch.obs, batch.action) - y) ** 2).mean()
    loss.backward()
    opt = torch.optim.Adam(critic.parameters(), lr=cfg.critic_lr)
    opt.step()
    old_target = {k: v.clone() for k, v in agent.critic_target.state_dict().items()}
    res = agent.update(batch)
    assert res.critic_loss == pytest.approx(float(loss.detach()), rel=1e-5)
    for k, v in agent.critic.state_dict().items():
        assert torch.allclose(v, critic.state_dict()[k], atol=1e-6), k
    # the target moved halfway (τ = 0.5) toward the updated online critic
    for k, v in agent.critic_target.state_dict().items():
        want = 0.5 * agent.critic.state_dict()[k] + 0.5 * old_target[k]
        assert torch.allclose(v, want, atol=1e-6), k


def test_actor_step_ascends_q_and_leaves_critic_alone() -> None:
    agent = DDPGAgent(OBS, TINY, seed=1)
    buf = ReplayBuffer(100, OBS, 5, np.random.default_rng(0), BATCH)
    _fill(buf, 50)
    batch = buf.sample()
    obs = batch.obs.clone()
    with torch.no_grad():
        q_before = agent.critic(obs, agent.actor(obs)).mean()
    critic_before = {k: v.clone() for k, v in agent.critic.state_dict().items()}
    # freeze the critic step to isolate the actor's: lr 0 critic
    agent.critic_opt.param_groups[0]["lr"] = 0.0
    agent.update(batch)
    for k, v in agent.critic.state_dict().items():
        assert torch.equal(v, critic_before[k])
    with torch.no_grad():
        q_after = agent.critic(obs, agent.actor(obs)).mean()
    assert q_after > q_before


def _plain_gradients(agent: DDPGAgent, batch: Batch) -> tuple[float, float, list, list]:
    """The textbook autograd losses and gradients: two separate critic passes, the actor
    loss back-propagated through the full critic (the reference for ``q_pair``)."""
    cfg = agent.config
    obs, act, rew, nobs, done = batch
    with torch.no_grad():
        y = td_target(rew, done, agent.critic_target(nobs, agent.actor_target(nobs)), cfg.gamma)
    pa, pc = list(agent.actor.parameters()), list(agent.critic.parameters())
    critic_loss = torch.mean((agent.critic(obs, act) - y) ** 2)
    gc = torch.autograd.grad(critic_loss, pc)
    a_pi, u = agent.actor.act_and_preact(obs)
    ex = u - u.clamp(-cfg.offset_l2_free, cfg.offset_l2_free) if cfg.offset_l2_free else u
    actor_loss = -agent.critic(obs, a_pi).mean() + cfg.offset_l2 * (ex * ex).sum(1).mean()
    ga = torch.autograd.grad(actor_loss, pa)
    return float(critic_loss.detach()), float(actor_loss.detach()), list(gc), list(ga)


@pytest.mark.parametrize(("z_size", "offset_l2", "free", "scale"),
                         [(7, 0.0, 0.0, 1.0), (0, 0.0, 0.0, 1.0), (7, 0.3, 0.0, 1.0),
                          (7, 0.3, 0.02, 1.0), (7, 0.3, 0.0, 0.37)])
def test_one_pass_gradients_match_plain_autograd(z_size: int, offset_l2: float, free: float,
                                                 scale: float) -> None:
    """The split critic product and the detached actor half give the textbook gradients:
    the critic's from its loss alone, the actor's through ∂Q/∂a at the current critic."""
    cfg = DDPGConfig(dec_rnn_size=16, num_mixture=3, offset_l2=offset_l2,
                     offset_l2_free=free, offset_scale=scale)
    obs_dim = z_size + 5
    agent = DDPGAgent(obs_dim, cfg, seed=2)
    buf = ReplayBuffer(100, obs_dim, 5, np.random.default_rng(0), BATCH)
    rng = np.random.default_rng(1)
    for _ in range(50):
        buf.add(rng.standard_normal(obs_dim), rng.uniform(-1, 1, 5), rng.random(),
                rng.standard_normal(obs_dim), bool(rng.random() < 0.2))
    for _ in range(3):  # move the targets away from the online nets first
        agent.update(buf.sample())
    batch = Batch(*(t.clone() for t in buf.sample()))
    critic_loss, actor_loss, gc, ga = _plain_gradients(agent, batch)
    res = agent.compute_gradients(batch)
    assert res.critic_loss == pytest.approx(critic_loss, rel=1e-5)
    assert res.actor_loss == pytest.approx(actor_loss, rel=1e-5)
    for p, want in zip(agent.critic.parameters(), gc, strict=True):
        assert torch.allclose(p.grad, want, atol=1e-6, rtol=1e-4)
    for p, want in zip(agent.actor.parameters(), ga, strict=True):
        assert torch.allclose(p.grad, want, atol=1e-6, rtol=1e-4)
    assert sum(float(g.abs().sum()) for g in ga) > 0
    if free:  # the margin must matter here: some pre-tanh offsets inside, some beyond it
        u = agent.actor.act_and_preact(batch.obs)[1].detach().abs()
        assert bool((u < free).any()) and bool((u > free).any())


@pytest.mark.parametrize(("clip", "decay"), [(1e-3, 0.0), (None, 0.1)])
def test_update_applies_norm_clip_and_weight_decay(clip: float | None, decay: float) -> None:
    """``grad_clip`` is a norm clip per network; weight decay is Adam's L2 term."""
    cfg = DDPGConfig(dec_rnn_size=16, num_mixture=3, grad_clip=clip,
                     critic_weight_decay=decay, actor_weight_decay=decay)
    agent = DDPGAgent(OBS, cfg, seed=4)
    buf = ReplayBuffer(100, OBS, 5, np.random.default_rng(0), BATCH)
    _fill(buf, 50)
    batch = buf.sample()
    twin = DDPGAgent(OBS, cfg, seed=4)
    twin.compute_gradients(batch)
    params = list(twin.critic.parameters())
    grads = [p.grad.clone() for p in params]
    norm = float(torch.linalg.vector_norm(torch.cat([g.reshape(-1) for g in grads])))
    if clip is not None:
        assert norm > clip  # the clip must bite in this case
        grads = [g * (clip / (norm + 1e-6)) for g in grads]
    ref = torch.optim.Adam([p.detach().clone().requires_grad_() for p in params],
                           lr=cfg.critic_lr, weight_decay=decay)
    for p, g in zip(ref.param_groups[0]["params"], grads, strict=True):
        p.grad = g
    ref.step()
    agent.update(batch)
    for got, want in zip(agent.critic.parameters(), ref.param_groups[0]["params"], strict=True):
        assert torch.allclose(got, want, atol=1e-6)


def test_actions_are_in_range_and_pen_values_are_probabilities() -> None:
    actor = Actor(7, TINY, torch.Generator().manual_seed(0))
    with torch.no_grad():
        a = actor(torch.randn(32, OBS) * 5)
    assert a.shape == (32, 5)
    assert float(a.abs().max()) <= 1.0
    probs = (a[:, 2:] + 1) / 2
    assert torch.allclose(probs.sum(1), torch.ones(32), atol=1e-5)


def test_pen_end_bias_keeps_the_start_policy_drawing() -> None:
    actor = Actor(7, DDPGConfig(dec_rnn_size=16, num_mixture=3),
                  torch.Generator().manual_seed(0))
    a = actor(torch.randn(256, OBS))
    ends = (a[:, 2:].argmax(1) == 2).float().mean()
    assert ends < 0.05


def test_replay_buffer_wraps_around() -> None:
    buf = ReplayBuffer(5, 2, 5, np.random.default_rng(0), 3)
    for i in range(8):
        buf.add(np.full(2, i), np.zeros(5), float(i), np.full(2, i + 1), False)
    assert len(buf) == 5
    assert sorted(buf.reward.tolist()) == [3.0, 4.0, 5.0, 6.0, 7.0]
    assert buf.pos == 3
    b = buf.sample()
    assert b.obs.shape == (3, 2)
    assert torch.equal(b.obs[:, 0], b.reward)
    assert torch.equal(b.next_obs[:, 0], b.reward + 1)


def test_replay_sampling_is_seeded() -> None:
    def draw(seed: int) -> np.ndarray:
        buf = ReplayBuffer(100, OBS, 5, np.random.default_rng(seed), 8)
        _fill(buf, 60)
        return np.stack([buf.sample().reward.numpy().copy() for _ in range(5)])

    assert np.array_equal(draw(1), draw(1))
    assert not np.array_equal(draw(1), draw(2))


def test_replay_rejects_empty_sampling() -> None:
    buf = ReplayBuffer(4, 2, 5, np.random.default_rng(0), 2)
    with pytest.raises(ValueError, match="empty"):
        buf.sample()


def test_ou_noise_statistics_and_reset() -> None:
    noise = OUNoise(5, np.random.default_rng(0), sigma=0.2, theta=0.15)
    xs = np.stack([noise() for _ in range(40_000)])
    # stationary AR(1): var = σ² / (1 − (1 − θ)²)
    var = 0.2**2 / (1 - 0.85**2)
    assert abs(xs[1000:].mean()) < 0.05
    assert xs[1000:].var() == pytest.approx(var, rel=0.1)
    lag1 = np.corrcoef(xs[1000:-1, 0], xs[1001:, 0])[0, 1]
    assert lag1 == pytest.approx(0.85, abs=0.03)  # temporally correlated, unlike Gaussian
    noise.reset()
    assert np.all(noise.state == 0.0)


def test_noise_is_seeded() -> None:
    a = OUNoise(5, np.random.default_rng(7))
    b = OUNoise(5, np.random.default_rng(7))
    assert np.array_equal(np.stack([a() for _ in range(10)]), np.stack([b() for _ in range(10)]))
    g = GaussianNoise(5, np.random.default_rng(7), sigma=0.5)
    xs = np.stack([g() for _ in range(20_000)])
    assert xs.std() == pytest.approx(0.5, rel=0.05)


def test_same_seed_same_agent_and_updates() -> None:
    def run(seed: int) -> dict[str, torch.Tensor]:
        agent = DDPGAgent(OBS, TINY, seed=seed)
        buf = ReplayBuffer(100, OBS, 5, np.random.default_rng(seed), BATCH)
        _fill(buf, 40)
        for _ in range(5):
            agent.update(buf.sample())
        return agent.state_tensors()

    a, b, c = run(0), run(0), run(1)
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not torch.equal(a["actor.w_out"], c["actor.w_out"])


def test_state_round_trip() -> None:
    agent = DDPGAgent(OBS, TINY, seed=0)
    buf = ReplayBuffer(100, OBS, 5, np.random.default_rng(0), BATCH)
    _fill(buf, 40)
    agent.update(buf.sample())
    other = DDPGAgent(OBS, TINY, seed=5)
    other.load_state_tensors(agent.state_tensors())
    batch = buf.sample()
    ra, rb = agent.update(batch), other.update(batch)
    assert ra == rb


def test_config_validation_names_the_field() -> None:
    # the config resolver (rl/config.py) relabels these with where the value came from
    with pytest.raises(InputError, match=r"^\[ddpg\] tau: must be in"):
        DDPGConfig(tau=0)
    with pytest.raises(InputError, match=r"\[ddpg\] noise: unknown noise 'pink'"):
        DDPGConfig(noise="pink")
    with pytest.raises(InputError, match=r"\[ddpg\] actor_lr: must be > 0"):
        DDPGConfig(actor_lr=-1)


def test_flop_count_at_paper_sizes() -> None:
    # 133 = z 128 ⊕ stroke 5; ≈ 1.9 GFLOP per update at batch 64, LSTM 512
    flops = matmul_flops_per_update(133, DDPGConfig(), 64)
    assert 1.7e9 < flops.textbook < 2.3e9
    assert flops.performed < 0.8 * flops.textbook


def _tiny_sketch_rnn(**kw):
    from vinci_cli.model.sketch_rnn import SketchRNN, SketchRNNConfig

    cfg = SketchRNNConfig(enc_rnn_size=8, dec_rnn_size=16, z_size=7, num_mixture=3,
                          scale_factor=25.0, **kw)
    return SketchRNN(cfg)


def test_actor_init_copies_the_decoder() -> None:
    """With the copied weights the actor's stroke is the decoder's greedy step."""
    model = _tiny_sketch_rnn()
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn(p.shape, generator=torch.Generator().manual_seed(1)) * 0.3)
    actor = Actor(7, TINY, torch.Generator().manual_seed(0))
    init_actor_from_sketch_rnn(actor, model, max_offset=12.5)
    z = torch.randn(4, 7)
    prev = torch.randn(4, 5)
    model.eval()  # no dropout
    mix, _ = model.step(prev, model.initial_state(z, 4), z)
    j = mix.pi_logits.argmax(1)
    mux = mix.mu_x.gather(1, j[:, None]).squeeze(1)
    a = actor(torch.cat((z, prev), 1))
    assert torch.allclose(a[:, 0], torch.tanh(mux * 25.0 / 12.5), atol=1e-5)
    assert torch.allclose((a[:, 2:] + 1) / 2, torch.softmax(mix.pen_logits, 1), atol=1e-5)


def test_actor_init_names_the_mismatch() -> None:
    model = _tiny_sketch_rnn()
    actor = Actor(7, DDPGConfig(dec_rnn_size=32, num_mixture=3),
                  torch.Generator().manual_seed(0))
    with pytest.raises(InputError, match=r"dec_rnn_size=16.*dec_rnn_size=32"):
        init_actor_from_sketch_rnn(actor, model, 12.5)
    uncond = _tiny_sketch_rnn(conditional=False)
    with pytest.raises(InputError, match="unconditional"):
        init_actor_from_sketch_rnn(Actor(7, TINY, torch.Generator()), uncond, 12.5)
