"""DDPG (Lillicrap et al. 2015, Algorithm 1) with a Sketch-RNN-shaped actor and critic.

The environment's observation is ``z ⊕ previous stroke``: ``z`` is the frozen encoder's latent
of the strokes so far, so it already summarises the history. The actor is therefore one
Sketch-RNN decoder step per environment step: the LSTM state is initialised from ``z``
(Ha & Eck 2017, eq. 4: ``[h0; c0] = tanh(W_z z + b_z)``), the input is ``previous stroke ⊕ z``
(section 3.2), and the MDN head becomes a deterministic stroke: the means of the most
probable mixture component, squashed into the action range with ``tanh``, and the pen values as
probabilities mapped to ``[-1, 1]``. The critic has the same shape over ``state ⊕ action``
and a scalar head (``Q(s, a)``).

Update (Algorithm 1): ``y = r + γ (1 − done) Q'(s', μ'(s'))``; the critic minimises
``(y − Q(s, a))²``; the actor ascends ``Q(s, μ(s))``; targets track the online networks with
``θ' ← τ θ + (1 − τ) θ'``.

For speed on a CPU (see :class:`DDPGAgent`): each network's parameters are views into one
flat buffer (Adam is one fused kernel, the soft update one ``lerp_``), each LSTM step is two
``addmm`` calls, the backward pass is written by hand so that only the needed products are
computed (checked against autograd in the tests), and replay samples land in preallocated
buffers. Soft update: Lillicrap et al. (2015), Algorithm 1, ``θ' ← τθ + (1 − τ)θ'``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor, nn

from vinci_cli.errors import InputError, ModelFormatError, TrainingError

STROKE_DIM = 5
ACTION_DIM = 5


@dataclass(frozen=True)
class DDPGConfig:
    """Hyperparameters of the DDPG agent (paper values unless a field says why not)."""

    actor_lr: float = 1e-4
    """Actor Adam learning rate. The paper uses 0.01; with Adam that overshoots the tanh/softmax
    output (see docs/ddpg.md for the runs), so the default is Lillicrap et al.'s 1e-4."""
    critic_lr: float = 1e-3
    """Critic Adam learning rate. The paper uses 0.02; the default is Lillicrap et al.'s 1e-3
    for the same reason as ``actor_lr``."""
    gamma: float = 0.99
    """Discount factor γ of the TD target."""
    tau: float = 0.01
    """Soft target update rate τ (θ' ← τθ + (1 − τ)θ')."""
    batch_size: int = 64
    """Minibatch size of each gradient step."""
    buffer_size: int = 100_000
    """Replay buffer capacity in transitions (a preallocated ring buffer)."""
    dec_rnn_size: int = 512
    """LSTM size of the actor (the Sketch-RNN decoder size) and of the critic."""
    num_mixture: int = 20
    """Mixture components of the actor's MDN head (Sketch-RNN's M)."""
    noise: str = "ou"
    """Exploration noise: ``ou`` (Ornstein–Uhlenbeck, the paper's) or ``gaussian``."""
    noise_sigma: float = 0.2
    """Noise scale σ in action units ([-1, 1])."""
    noise_offset_sigma: float | None = None
    """σ of the two offset dimensions in action units (None: ``noise_sigma``, as for the pen
    values); it decays in proportion to ``noise_sigma``. The paper's σ = 0.2 read in pixels,
    the unit of its stroke offsets, is 0.2 / 12.5 (max_offset) = 0.016, what
    configs/paper-black-pixels.toml uses."""
    noise_theta: float = 0.15
    """OU mean reversion θ."""
    noise_mu: float = 0.0
    """OU long-run mean μ."""
    noise_final_sigma: float | None = 0.02
    """σ reached at the end of training by linear decay (None: keep ``noise_sigma``), so that
    late episodes show what the policy draws rather than the noise."""
    learning_starts: int = 256
    """Environment steps collected before the first gradient step."""
    train_freq: int = 1
    """Environment steps between gradient phases (1 = per-step updates, Algorithm 1)."""
    gradient_steps: int = 1
    """Gradient steps per phase."""
    actor_init: str | None = None
    """Model spec (``store.load_model``) whose decoder initialises the actor, or None."""
    actor_weight_decay: float = 0.0
    """L2 weight decay of the actor optimiser."""
    critic_weight_decay: float = 0.0
    """L2 weight decay of the critic optimiser (Lillicrap et al. used 1e-2)."""
    offset_l2: float = 1.0
    """Weight λ of ``λ·mean‖k·μ‖²`` on the actor's pre-tanh offsets in the actor loss: keeps
    the offsets out of tanh saturation, where DDPG's gradient vanishes (docs/ddpg.md). Its
    pull is relative to the critic's values: with per-step scores (returns up to ±100) 1.0
    leaves long strokes possible; with the env's ``reward_mode="delta"`` (returns within ±2)
    it is 100 times stronger, and 0.01 gives the same balance."""
    offset_l2_free: float = 0.0
    """Pre-tanh offset magnitude that ``offset_l2`` leaves alone: the penalty is
    ``λ·mean‖max(|u| − free, 0)‖²``. 0 is a plain L2 pull towards zero offsets; e.g. 2.0
    (tanh 0.96) only guards against saturation and lets the critic alone set the offsets."""
    grad_clip: float | None = None
    """Max gradient norm per network (None: no clipping, as in Lillicrap et al.); a guard
    for high learning rates such as the paper's."""
    pen_end_bias: float = -4.0
    """Initial bias of the actor's pen-end logit: with an untrained actor the episode-ending
    pen value would win a third of the time; this makes the start policy draw full episodes
    while leaving ending learnable."""
    offset_scale: float = 1.0
    """Actor offset = tanh(offset_scale · μ). With ``actor_init`` it becomes the model's
    scale_factor / max_offset so small strokes match the pretrained decoder's pixels."""

    def __post_init__(self) -> None:
        for name in ("actor_lr", "critic_lr", "batch_size", "buffer_size", "dec_rnn_size",
                     "num_mixture", "train_freq", "gradient_steps", "offset_scale"):
            value = getattr(self, name)
            if value <= 0:
                raise InputError(f"--{name.replace('_', '-')}: must be > 0, got {value}")
        if not 0.0 <= self.gamma <= 1.0:
            raise InputError(f"--gamma: must be in [0, 1], got {self.gamma}")
        if not 0.0 < self.tau <= 1.0:
            raise InputError(f"--tau: must be in (0, 1], got {self.tau}")
        if self.noise not in ("ou", "gaussian"):
            raise InputError(f"--noise: unknown noise {self.noise!r} (use ou or gaussian)")
        if self.offset_l2_free < 0:
            raise InputError(f"--offset-l2-free: must be >= 0, got {self.offset_l2_free}")
        if self.noise_sigma < 0:
            raise InputError(f"--noise-sigma: must be >= 0, got {self.noise_sigma}")
        if self.noise_offset_sigma is not None and self.noise_offset_sigma < 0:
            raise InputError(f"--noise-offset-sigma: must be >= 0, got {self.noise_offset_sigma}")
        if self.noise_final_sigma is not None and self.noise_final_sigma < 0:
            raise InputError(f"--noise-final-sigma: must be >= 0, got {self.noise_final_sigma}")
        if self.learning_starts < 0:
            raise InputError(f"--learning-starts: must be >= 0, got {self.learning_starts}")

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


# ---------------------------------------------------------------- networks


def _uniform(shape: tuple[int, ...], bound: float, gen: torch.Generator) -> Tensor:
    return (torch.rand(shape, generator=gen) * 2.0 - 1.0) * bound


class _DecoderCell(nn.Module):
    """One Sketch-RNN decoder step from a z-initialised state: ``h1 = LSTM([x, z], tanh(Wz+b))``.

    Weights are stored as ``(in, out)`` so each step is ``addmm``; the layout is Sketch-RNN's
    (``vinci_cli.model.sketch_rnn.LSTMCell``): gates in TensorFlow order ``i, j, f, o`` and the
    forget bias (1.0) folded into the bias of the ``f`` block.
    """

    def __init__(self, z_size: int, in_size: int, hidden: int, gen: torch.Generator) -> None:
        super().__init__()
        self.z_size, self.in_size, self.hidden = z_size, in_size, hidden
        bz = 1.0 / math.sqrt(max(z_size, 1))
        bh = 1.0 / math.sqrt(hidden)
        self.w_init = nn.Parameter(_uniform((z_size, 2 * hidden), bz, gen))
        self.b_init = nn.Parameter(_uniform((2 * hidden,), bz, gen))
        # rows: [x (in_size) ; h0 (hidden)] → 4 gates
        self.w_gates = nn.Parameter(_uniform((in_size + hidden, 4 * hidden), bh, gen))
        b = _uniform((4 * hidden,), bh, gen)
        b[2 * hidden : 3 * hidden] += 1.0  # forget-gate bias 1 (Sketch-RNN / Magenta)
        self.b_gates = nn.Parameter(b)

    def forward(self, z: Tensor, x: Tensor) -> Tensor:
        hc = torch.tanh(torch.addmm(self.b_init, z, self.w_init))
        h0, c0 = hc.split(self.hidden, dim=1)
        gates = torch.addmm(self.b_gates, torch.cat((x, h0), dim=1), self.w_gates)
        i, j, f, o = gates.chunk(4, dim=1)
        c1 = torch.sigmoid(f) * c0 + torch.sigmoid(i) * torch.tanh(j)
        return torch.sigmoid(o) * torch.tanh(c1)


class Actor(nn.Module):
    """μ(s): a Sketch-RNN decoder step whose MDN head yields one deterministic stroke.

    Observation ``s = z ⊕ previous stroke``; LSTM input ``previous stroke ⊕ z``. The head has
    rows ``[pen (3) | π (M) | μx (M) | μy (M)]`` (σ and ρ of the MDN are not needed for the
    deterministic stroke). Action = ``(tanh(k·μx[j]), tanh(k·μy[j]), 2·softmax(pen) − 1)`` with
    ``j = argmax π``.
    """

    def __init__(self, z_size: int, config: DDPGConfig, gen: torch.Generator) -> None:
        super().__init__()
        self.z_size = z_size
        m, hidden = config.num_mixture, config.dec_rnn_size
        self.num_mixture = m
        self.cell = _DecoderCell(z_size, STROKE_DIM + z_size, hidden, gen)
        bh = 1.0 / math.sqrt(hidden)
        self.w_out = nn.Parameter(_uniform((hidden, 3 + 3 * m), bh, gen))
        b = _uniform((3 + 3 * m,), bh, gen)
        b[2] += config.pen_end_bias
        self.b_out = nn.Parameter(b)
        self.register_buffer("offset_scale", torch.tensor(float(config.offset_scale)))

    def forward(self, obs: Tensor) -> Tensor:
        z, prev = obs[:, : self.z_size], obs[:, self.z_size :]
        h = self.cell(z, torch.cat((prev, z), dim=1))
        out = torch.addmm(self.b_out, h, self.w_out)
        m = self.num_mixture
        pen, pi, mu = out[:, :3], out[:, 3 : 3 + m], out[:, 3 + m :].view(-1, 2, m)
        j = pi.argmax(dim=1)
        mu_j = mu.gather(2, j.view(-1, 1, 1).expand(-1, 2, 1)).squeeze(2)
        return torch.cat((torch.tanh(self.preact(obs, mu_j)), 2.0 * torch.softmax(pen, 1) - 1.0), 1)

    def preact(self, obs: Tensor, mu_j: Tensor | None = None) -> Tensor:
        """The offsets before the tanh, ``k·μ[j]`` (what ``offset_l2`` penalises)."""
        if mu_j is None:
            z, prev = obs[:, : self.z_size], obs[:, self.z_size :]
            out = torch.addmm(self.b_out, self.cell(z, torch.cat((prev, z), dim=1)), self.w_out)
            m = self.num_mixture
            j = out[:, 3 : 3 + m].argmax(dim=1)
            mu = out[:, 3 + m :].view(-1, 2, m)
            mu_j = mu.gather(2, j.view(-1, 1, 1).expand(-1, 2, 1)).squeeze(2)
        return self.offset_scale * mu_j


class Critic(nn.Module):
    """Q(s, a): the decoder shape over ``state ⊕ action`` with a scalar head."""

    def __init__(self, z_size: int, config: DDPGConfig, gen: torch.Generator) -> None:
        super().__init__()
        self.z_size = z_size
        hidden = config.dec_rnn_size
        self.cell = _DecoderCell(z_size, STROKE_DIM + z_size + ACTION_DIM, hidden, gen)
        bh = 1.0 / math.sqrt(hidden)
        self.w_out = nn.Parameter(_uniform((hidden, 1), bh, gen))
        self.b_out = nn.Parameter(torch.zeros(1))

    def forward(self, obs: Tensor, action: Tensor) -> Tensor:
        z, prev = obs[:, : self.z_size], obs[:, self.z_size :]
        h = self.cell(z, torch.cat((prev, z, action), dim=1))
        return torch.addmm(self.b_out, h, self.w_out).squeeze(1)


# ---------------------------------------------------------------- replay buffer and noise


class Batch(NamedTuple):
    obs: Tensor
    action: Tensor
    reward: Tensor
    next_obs: Tensor
    done: Tensor


class ReplayBuffer:
    """Preallocated numpy ring buffer of transitions; sampling uses its own Generator."""

    def __init__(self, capacity: int, obs_dim: int, action_dim: int, rng: np.random.Generator,
                 batch_size: int) -> None:
        if capacity <= 0:
            raise ValueError(f"replay capacity must be > 0, got {capacity}")
        self.capacity, self.rng = capacity, rng
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.action = np.zeros((capacity, action_dim), np.float32)
        self.reward = np.zeros(capacity, np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.done = np.zeros(capacity, np.float32)
        self.pos = 0
        self.size = 0
        # sampled batches are written into these (no allocation per update)
        self._out = Batch(
            torch.zeros(batch_size, obs_dim), torch.zeros(batch_size, action_dim),
            torch.zeros(batch_size), torch.zeros(batch_size, obs_dim), torch.zeros(batch_size),
        )

    def __len__(self) -> int:
        return self.size

    def add(self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray,
            done: bool) -> None:
        i = self.pos
        self.obs[i], self.action[i], self.reward[i] = obs, action, reward
        self.next_obs[i], self.done[i] = next_obs, float(done)
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    _FIELDS = ("obs", "action", "reward", "next_obs", "done")

    def state_arrays(self) -> dict[str, np.ndarray]:
        """The stored transitions (ring layout), ``pos`` and ``capacity``, for checkpoints."""
        out = {k: getattr(self, k)[: self.size] for k in self._FIELDS}
        out["pos"] = np.array(self.pos, np.int64)
        out["capacity"] = np.array(self.capacity, np.int64)
        return out

    def load_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        """Restore :meth:`state_arrays`: with the same capacity the identical buffer (so the
        same samples follow), otherwise the newest transitions that fit, oldest first."""
        n, pos = len(arrays["reward"]), int(arrays["pos"])
        if int(arrays["capacity"]) == self.capacity:
            for k in self._FIELDS:
                getattr(self, k)[:n] = arrays[k]
            self.size, self.pos = n, pos
            return
        order = np.roll(np.arange(n), -pos)[-self.capacity:]  # chronological, newest kept
        for k in self._FIELDS:
            getattr(self, k)[: len(order)] = arrays[k][order]
        self.size = len(order)
        self.pos = self.size % self.capacity

    def sample_indices(self, n: int) -> np.ndarray:
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        return self.rng.integers(0, self.size, size=n)

    def sample(self, n: int | None = None) -> Batch:
        """A minibatch as CPU tensors (the preallocated ones when ``n`` is the batch size)."""
        n = n or self._out.obs.shape[0]
        idx = self.sample_indices(n)
        if n == self._out.obs.shape[0]:
            out = self._out
            for src, dst in zip((self.obs, self.action, self.reward, self.next_obs, self.done),
                                out, strict=True):
                np.take(src, idx, axis=0, out=dst.numpy())
            return out
        return Batch(*(torch.from_numpy(a[idx]) for a in
                       (self.obs, self.action, self.reward, self.next_obs, self.done)))


class OUNoise:
    """Ornstein–Uhlenbeck process ``x ← x + θ(μ − x) + σ·N(0, 1)`` (dt = 1; Lillicrap et al. §7)."""

    def __init__(self, size: int, rng: np.random.Generator, sigma: float | np.ndarray = 0.2,
                 theta: float = 0.15, mu: float = 0.0) -> None:
        self.size, self.rng, self.sigma, self.theta, self.mu = size, rng, sigma, theta, mu
        self.state = np.full(size, mu, np.float64)

    def reset(self) -> None:
        self.state = np.full(self.size, self.mu, np.float64)

    def __call__(self) -> np.ndarray:
        self.state = (self.state + self.theta * (self.mu - self.state)
                      + self.sigma * self.rng.standard_normal(self.size))
        return self.state.astype(np.float32)


class GaussianNoise:
    """Independent ``N(0, σ²)`` noise per step."""

    def __init__(self, size: int, rng: np.random.Generator,
                 sigma: float | np.ndarray = 0.2) -> None:
        self.size, self.rng, self.sigma = size, rng, sigma

    def reset(self) -> None:
        pass

    def __call__(self) -> np.ndarray:
        return (self.sigma * self.rng.standard_normal(self.size)).astype(np.float32)


def noise_sigma_at(config: DDPGConfig, episode: int, episodes: int) -> float:
    """The pen values' σ for 0-based ``episode`` of ``episodes``: linear from ``noise_sigma``
    at the first to ``noise_final_sigma`` at the last (constant when that is None)."""
    if config.noise_final_sigma is None or episodes <= 1:
        return config.noise_sigma
    frac = min(1.0, episode / (episodes - 1))
    return config.noise_sigma + (config.noise_final_sigma - config.noise_sigma) * frac


def noise_sigmas(config: DDPGConfig, sigma: float | None = None) -> np.ndarray:
    """Per-dimension σ ``(dx, dy, p1, p2, p3)`` when the pen values' σ is ``sigma``
    (default ``noise_sigma``); the offsets' σ keeps its ratio to it."""
    sigma = config.noise_sigma if sigma is None else sigma
    off = sigma
    if config.noise_offset_sigma is not None:
        off = (config.noise_offset_sigma * sigma / config.noise_sigma if config.noise_sigma > 0
               else config.noise_offset_sigma)
    return np.array([off, off, sigma, sigma, sigma], np.float64)


def make_noise(config: DDPGConfig, rng: np.random.Generator) -> OUNoise | GaussianNoise:
    sigma = noise_sigmas(config)
    if config.noise == "ou":
        return OUNoise(ACTION_DIM, rng, sigma, config.noise_theta, config.noise_mu)
    return GaussianNoise(ACTION_DIM, rng, sigma)


# ---------------------------------------------------------------- the agent


class UpdateResult(NamedTuple):
    actor_loss: float
    critic_loss: float


def _excess(u: Tensor, free: float) -> Tensor:
    """The part of the pre-tanh offsets ``u`` beyond ``±free`` (``u`` itself when free = 0)."""
    return u if free <= 0.0 else u - u.clamp(-free, free)


def soft_update(target: list[Tensor], online: list[Tensor], tau: float) -> None:
    """θ' ← τθ + (1 − τ)θ' (Lillicrap et al. 2015, Algorithm 1), in place on ``target``."""
    torch._foreach_lerp_(target, online, tau)


def td_target(reward: Tensor, done: Tensor, next_q: Tensor, gamma: float) -> Tensor:
    """``y = r + γ (1 − done) Q'(s', μ'(s'))`` (Algorithm 1)."""
    return reward + gamma * (1.0 - done) * next_q


def _flatten_parameters(module: nn.Module) -> Tensor:
    """Move ``module``'s parameters into one flat buffer (each becomes a view of it)."""
    params = list(module.parameters())
    ref = params[0]
    flat = torch.zeros(sum(p.numel() for p in params), dtype=ref.dtype, device=ref.device)
    offset = 0
    for p in params:
        n = p.numel()
        flat[offset : offset + n].copy_(p.data.reshape(-1))
        p.data = flat[offset : offset + n].view_as(p)
        offset += n
    return flat


def _views(module: nn.Module, flat: Tensor) -> dict[str, Tensor]:
    """Views of ``flat`` laid out like ``module``'s (flattened) parameters, by name."""
    out, offset = {}, 0
    for name, p in module.named_parameters():
        out[name] = flat[offset : offset + p.numel()].view_as(p)
        offset += p.numel()
    return out


class _CellCache(NamedTuple):
    xin: Tensor  # [x, h0]
    hc: Tensor  # tanh(W z + b) = [h0, c0]
    act: Tensor  # gate activations σ(i), tanh(j), σ(f), σ(o)
    tc: Tensor  # tanh(c1)
    h1: Tensor


def _cell_forward(p: dict[str, Tensor], z: Tensor, x: Tensor, hidden: int) -> _CellCache:
    """The decoder step of :class:`_DecoderCell`, keeping what the backward pass needs."""
    hc = torch.addmm(p["cell.b_init"], z, p["cell.w_init"]).tanh_()
    xin = torch.cat((x, hc[:, :hidden]), 1)
    return _cell_gates(xin, hc, torch.addmm(p["cell.b_gates"], xin, p["cell.w_gates"]), hidden)


def _cell_gates(xin: Tensor, hc: Tensor, gates: Tensor, hidden: int) -> _CellCache:
    act = torch.sigmoid(gates)
    act[:, hidden : 2 * hidden] = torch.tanh(gates[:, hidden : 2 * hidden])
    si, tj, sf, so = act.split(hidden, 1)
    c1 = sf * hc[:, hidden:] + si * tj
    tc = c1.tanh_()
    return _CellCache(xin, hc, act, tc, so * tc)


def _cell_backward(cache: _CellCache, dh1: Tensor, hidden: int) -> tuple[Tensor, Tensor]:
    """(dG, dc0) of the gates pre-activations and the initial cell state from dh1."""
    si, tj, sf, so = cache.act.split(hidden, 1)
    c0 = cache.hc[:, hidden:]
    dc1 = dh1 * so * (1.0 - cache.tc * cache.tc)
    d_act = torch.empty_like(cache.act)
    di, dj, df, do = d_act.split(hidden, 1)
    torch.mul(dc1, tj, out=di)
    torch.mul(dc1, si, out=dj)
    torch.mul(dc1, c0, out=df)
    torch.mul(dh1, cache.tc, out=do)
    # σ' = σ(1 − σ) for i, f, o; tanh' = 1 − tanh² for j
    deriv = cache.act * (1.0 - cache.act)
    deriv[:, hidden : 2 * hidden] = 1.0 - tj * tj
    return d_act.mul_(deriv), dc1 * sf


def _cell_weight_grads(p: dict[str, Tensor], g: dict[str, Tensor], cache: _CellCache,
                       z: Tensor, d_gates: Tensor, dc0: Tensor, hidden: int) -> None:
    """Weight gradients of the cell into the views ``g`` (written with ``out=``)."""
    torch.mm(cache.xin.t(), d_gates, out=g["cell.w_gates"])
    torch.sum(d_gates, 0, out=g["cell.b_gates"])
    n_in = cache.xin.shape[1] - hidden
    d_hc = torch.empty_like(cache.hc)
    torch.mm(d_gates, p["cell.w_gates"][n_in:].t(), out=d_hc[:, :hidden])
    d_hc[:, hidden:] = dc0
    d_hc.mul_(1.0 - cache.hc * cache.hc)
    torch.mm(z.t(), d_hc, out=g["cell.w_init"])
    torch.sum(d_hc, 0, out=g["cell.b_init"])


class DDPGAgent:
    """Actor, critic, their targets and optimisers; ``update`` is one Algorithm-1 step.

    Each network's parameters live in one flat buffer (``actor_flat`` …) so that the Adam
    step, gradient clipping and the soft target update are a few vector ops. ``update`` uses
    a hand-written backward pass (checked against autograd in the tests by
    :meth:`reference_gradients`) that skips work autograd would do: the critic's shared
    ``z`` and previous-stroke terms are computed once for ``Q(s, a)`` and ``Q(s, μ(s))``, and
    the actor's gradient through the critic needs only ``∂Q/∂a`` (5 columns), not the
    critic's full input gradient. Adam is PyTorch's fused kernel over each flat buffer. Both
    gradients are taken at the current networks
    (critic and actor step together), then the targets move.
    """

    def __init__(self, obs_dim: int, config: DDPGConfig, seed: int,
                 device: torch.device | str = "cpu") -> None:
        if obs_dim < STROKE_DIM:
            raise InputError(f"observation size {obs_dim} is too small for z ⊕ stroke")
        # obs_dim == 5 (an env without encoder): z is empty and h0, c0 = tanh(b)
        self.config, self.obs_dim, self.device = config, obs_dim, torch.device(device)
        self.z_size = obs_dim - STROKE_DIM
        gen = torch.Generator().manual_seed(int(seed))
        self.actor = Actor(self.z_size, config, gen)
        self.critic = Critic(self.z_size, config, gen)
        self.actor_target = Actor(self.z_size, config, gen)
        self.critic_target = Critic(self.z_size, config, gen)
        for net in self._nets().values():
            net.to(self.device)
            net.requires_grad_(False)  # gradients are computed by hand (see update)
        self.actor_flat = _flatten_parameters(self.actor)
        self.critic_flat = _flatten_parameters(self.critic)
        self.actor_target_flat = _flatten_parameters(self.actor_target)
        self.critic_target_flat = _flatten_parameters(self.critic_target)
        self.actor_target_flat.copy_(self.actor_flat)
        self.critic_target_flat.copy_(self.critic_flat)
        self.actor_grad = torch.zeros_like(self.actor_flat)
        self.critic_grad = torch.zeros_like(self.critic_flat)
        # one fused Adam kernel per network over its flat buffer (a single memory pass)
        self.actor_flat.grad, self.critic_flat.grad = self.actor_grad, self.critic_grad
        self.actor_opt = torch.optim.Adam([self.actor_flat], lr=config.actor_lr,
                                          weight_decay=config.actor_weight_decay, fused=True)
        self.critic_opt = torch.optim.Adam([self.critic_flat], lr=config.critic_lr,
                                           weight_decay=config.critic_weight_decay, fused=True)
        self._pa = _views(self.actor, self.actor_flat)
        self._pc = _views(self.critic, self.critic_flat)
        self._pat = _views(self.actor_target, self.actor_target_flat)
        self._pct = _views(self.critic_target, self.critic_target_flat)
        self._ga = _views(self.actor, self.actor_grad)
        self._gc = _views(self.critic, self.critic_grad)
        self.updates = 0

    # -- acting
    @torch.no_grad()
    def act(self, obs: np.ndarray, target: bool = False) -> np.ndarray:
        """The deterministic action μ(s) (or μ'(s)) for one observation, float32 in [-1, 1]."""
        net = self.actor_target if target else self.actor
        x = torch.as_tensor(np.asarray(obs, np.float32), device=self.device).view(1, -1)
        return net(x)[0].cpu().numpy()

    # -- learning
    def _actor_forward(self, p: dict[str, Tensor], obs: Tensor
                       ) -> tuple[Tensor, _CellCache, Tensor, Tensor]:
        zs, h, m = self.z_size, self.config.dec_rnn_size, self.config.num_mixture
        z, prev = obs[:, :zs], obs[:, zs:]
        cache = _cell_forward(p, z, torch.cat((prev, z), 1), h)
        out = torch.addmm(p["b_out"], cache.h1, p["w_out"])
        j = out[:, 3 : 3 + m].argmax(1)
        mu = out[:, 3 + m :].view(-1, 2, m).gather(2, j.view(-1, 1, 1).expand(-1, 2, 1))
        u = self.actor.offset_scale * mu.squeeze(2)
        probs = torch.softmax(out[:, :3], 1)
        return torch.cat((torch.tanh(u), 2.0 * probs - 1.0), 1), cache, probs, j, u

    @torch.no_grad()
    def compute_gradients(self, batch: Batch) -> UpdateResult:
        """Critic and actor loss gradients into ``critic_grad`` / ``actor_grad`` (by hand).

        Critic: ``L = mean (Q(s, a) − y)²`` with ``y`` from the target networks; actor:
        ``J = −mean Q(s, μ(s)) + λ·mean‖u‖²`` (the deterministic policy gradient of
        Algorithm 1, plus the ``offset_l2`` penalty on the pre-tanh offsets ``u``).
        """
        cfg, dev = self.config, self.device
        obs, act, rew, nobs, done = (t.to(dev, non_blocking=True) for t in batch)
        b, h, zs, m = obs.shape[0], cfg.dec_rnn_size, self.z_size, cfg.num_mixture
        pa, pc, ga, gc = self._pa, self._pc, self._ga, self._gc
        # y = r + γ (1 − done) Q'(s', μ'(s'))
        next_a = self._actor_forward(self._pat, nobs)[0]
        zn, prevn = nobs[:, :zs], nobs[:, zs:]
        qn = torch.addmm(self._pct["b_out"], _cell_forward(
            self._pct, zn, torch.cat((prevn, zn, next_a), 1), h).h1, self._pct["w_out"])
        y = td_target(rew, done, qn.squeeze(1), cfg.gamma)
        # μ(s)
        a_pi, a_cache, probs, j, u = self._actor_forward(pa, obs)
        # Q(s, a) and Q(s, μ(s)) in one pass: the z, previous-stroke and h0 terms are shared
        z, prev = obs[:, :zs], obs[:, zs:]
        hc = torch.addmm(pc["cell.b_init"], z, pc["cell.w_init"]).tanh_()
        w_g = pc["cell.w_gates"]
        n_s = STROKE_DIM + zs  # rows of w_gates for [prev, z]; then action; then h0
        xs = torch.cat((prev, z), 1)
        shared = torch.addmm(pc["cell.b_gates"], xs, w_g[:n_s])
        shared.addmm_(hc[:, :h], w_g[n_s + ACTION_DIM :])
        acts = torch.cat((act, a_pi), 0)
        gates = torch.addmm(shared.repeat(2, 1), acts, w_g[n_s : n_s + ACTION_DIM])
        xin = torch.cat((xs.repeat(2, 1), acts, hc[:, :h].repeat(2, 1)), 1)
        c_cache = _cell_gates(xin, hc.repeat(2, 1), gates, h)
        q = torch.addmm(pc["b_out"], c_cache.h1, pc["w_out"]).squeeze(1)
        q_data, q_pi = q[:b], q[b:]
        critic_loss = torch.mean((q_data - y) ** 2)
        lam = cfg.offset_l2
        ex = _excess(u, cfg.offset_l2_free)
        actor_loss = -q_pi.mean() + lam * (ex * ex).sum(1).mean()
        # ∂/∂q: 2(q − y)/B for the critic loss, −1/B for the actor loss
        dq = torch.cat((2.0 * (q_data - y) / b, torch.full_like(q_pi, -1.0 / b)))
        dh1 = dq[:, None] * pc["w_out"][:, 0][None, :]
        d_gates, dc0 = _cell_backward(c_cache, dh1, h)
        # critic weights: the first half (critic loss) only
        torch.mm(c_cache.h1[:b].t(), dq[:b, None], out=gc["w_out"])
        gc["b_out"].fill_(float(dq[:b].sum()))
        half = _CellCache(xin[:b], hc, c_cache.act[:b], c_cache.tc[:b], c_cache.h1[:b])
        _cell_weight_grads(pc, gc, half, z, d_gates[:b], dc0[:b], h)
        # ∂Q/∂a at a = μ(s): only the action rows of the critic's input gradient
        da = d_gates[b:] @ w_g[n_s : n_s + ACTION_DIM].t()
        # back through the actor's deterministic head
        d_out = torch.zeros(b, 3 + 3 * m, device=dev, dtype=obs.dtype)
        off = a_pi[:, :2]
        d_mu = (da[:, :2] * (1.0 - off * off) + (2.0 * lam / b) * ex) * self.actor.offset_scale
        d_out.scatter_(1, (3 + m + j).view(-1, 1), d_mu[:, :1])
        d_out.scatter_(1, (3 + 2 * m + j).view(-1, 1), d_mu[:, 1:])
        dp = 2.0 * da[:, 2:]
        d_out[:, :3] = probs * (dp - (probs * dp).sum(1, keepdim=True))
        torch.mm(a_cache.h1.t(), d_out, out=ga["w_out"])
        torch.sum(d_out, 0, out=ga["b_out"])
        d_gates_a, dc0_a = _cell_backward(a_cache, d_out @ pa["w_out"].t(), h)
        _cell_weight_grads(pa, ga, a_cache, z, d_gates_a, dc0_a, h)
        return UpdateResult(float(actor_loss), float(critic_loss))

    def reference_gradients(self, batch: Batch) -> tuple[UpdateResult, Tensor, Tensor]:
        """The same losses and flat gradients by autograd (for testing ``compute_gradients``)."""
        cfg = self.config
        obs, act, rew, nobs, done = (t.to(self.device) for t in batch)
        with torch.no_grad():
            y = td_target(rew, done, self.critic_target(nobs, self.actor_target(nobs)), cfg.gamma)
        pa, pc = list(self.actor.parameters()), list(self.critic.parameters())
        for p in (*pa, *pc):
            p.requires_grad_(True)
        try:
            critic_loss = torch.mean((self.critic(obs, act) - y) ** 2)
            gc = torch.autograd.grad(critic_loss, pc)
            ex = _excess(self.actor.preact(obs), cfg.offset_l2_free)
            actor_loss = (-self.critic(obs, self.actor(obs)).mean()
                          + cfg.offset_l2 * (ex * ex).sum(1).mean())
            ga = torch.autograd.grad(actor_loss, pa)
        finally:
            for p in (*pa, *pc):
                p.requires_grad_(False)
        flat = lambda gs: torch.cat([g.reshape(-1) for g in gs])  # noqa: E731
        return (UpdateResult(float(actor_loss.detach()), float(critic_loss.detach())),
                flat(ga), flat(gc))

    def update(self, batch: Batch) -> UpdateResult:
        """One DDPG step: both gradients, clipping, Adam, then ``θ' ← τθ + (1 − τ)θ'``."""
        cfg = self.config
        res = self.compute_gradients(batch)
        if not (math.isfinite(res.actor_loss) and math.isfinite(res.critic_loss)):
            raise TrainingError(
                f"DDPG diverged at update {self.updates + 1} (actor loss {res.actor_loss}, "
                f"critic loss {res.critic_loss}); lower --actor-lr / --critic-lr"
            )
        with torch.no_grad():
            for grad, opt in ((self.critic_grad, self.critic_opt),
                              (self.actor_grad, self.actor_opt)):
                if cfg.grad_clip is not None:
                    norm = float(torch.linalg.vector_norm(grad))
                    if norm > cfg.grad_clip:
                        grad.mul_(cfg.grad_clip / (norm + 1e-6))
                opt.step()
            self.actor_target_flat.lerp_(self.actor_flat, cfg.tau)
            self.critic_target_flat.lerp_(self.critic_flat, cfg.tau)
        self.updates += 1
        return res

    # -- state
    def state_tensors(self) -> dict[str, Tensor]:
        """Every network weight and Adam moment, flat names → tensors (for safetensors)."""
        out: dict[str, Tensor] = {}
        for prefix, net in self._nets().items():
            for k, v in net.state_dict().items():
                out[f"{prefix}.{k}"] = v.detach().cpu().clone().contiguous()
        for prefix, opt in (("actor_opt", self.actor_opt), ("critic_opt", self.critic_opt)):
            for k, v in opt.state[opt.param_groups[0]["params"][0]].items():
                out[f"{prefix}.{k}"] = v.detach().cpu().clone().reshape(v.shape)
        return out

    def load_state_tensors(self, tensors: dict[str, Tensor], weights_only: bool = False) -> None:
        """Restore from :meth:`state_tensors` (shapes must match this agent's config)."""
        with torch.no_grad():
            for prefix, net in self._nets().items():
                own = net.state_dict()
                for k, v in own.items():
                    src = tensors.get(f"{prefix}.{k}")
                    if src is None:
                        if prefix.endswith("target") and weights_only:
                            continue
                        raise ModelFormatError(f"checkpoint has no tensor {prefix}.{k}")
                    if src.shape != v.shape:
                        raise ModelFormatError(
                            f"checkpoint tensor {prefix}.{k} has shape {tuple(src.shape)}, "
                            f"the agent expects {tuple(v.shape)}")
                    v.copy_(src)  # in place: the parameters stay views of the flat buffers
            if weights_only:
                return
            for prefix, opt in (("actor_opt", self.actor_opt), ("critic_opt", self.critic_opt)):
                flat = opt.param_groups[0]["params"][0]
                state = {k.split(".", 1)[1]: v.to(flat.device).clone()
                         for k, v in tensors.items() if k.startswith(prefix + ".")}
                if state:  # Adam keeps the tensors it is given: clones, never aliases
                    opt.state[flat] = state

    def _nets(self) -> dict[str, nn.Module]:
        return {"actor": self.actor, "critic": self.critic, "actor_target": self.actor_target,
                "critic_target": self.critic_target}

    # -- initialisation from a pretrained Sketch-RNN
    def init_actor_from(self, model: Any, max_offset: float) -> None:
        """Copy a pretrained Sketch-RNN decoder (z projection, LSTM, MDN head) into the actor.

        Raises :class:`InputError` naming the first tensor whose shape does not match.
        """
        init_actor_from_sketch_rnn(self.actor, model, max_offset)
        with torch.no_grad():
            self.actor_target_flat.copy_(self.actor_flat)
            self.actor_target.offset_scale.copy_(self.actor.offset_scale)


def init_actor_from_sketch_rnn(actor: Actor, model: Any, max_offset: float) -> None:
    """Copy a conditional Sketch-RNN decoder (``model.sketch_rnn.SketchRNN``) into ``actor``.

    Copies the z → (h0, c0) projection ``decoder.init``, the LSTM kernels ``weight_ih``
    (rows: stroke then z, as the actor's input) and ``weight_hh``, the bias with the model's
    forget bias folded in, and the output rows ``pen, π, μx, μy`` of the MDN layer; sets the
    offset squash to ``scale_factor / max_offset`` so the actor's offsets are the decoder's
    means in pixels (up to the tanh). Raises :class:`InputError` naming a mismatch.
    """
    cfg = getattr(model, "config", None)
    dec = getattr(model, "decoder", None)
    if cfg is None or dec is None:
        raise InputError("--actor-init: the model has no Sketch-RNN decoder to copy")
    if not cfg.conditional or dec.init is None:
        raise InputError("--actor-init: the model is unconditional (no z input); the actor needs z")
    if cfg.layer_norm:
        raise InputError("--actor-init: layer-norm decoders cannot be copied into the actor")
    hidden, z_size, m = actor.cell.hidden, actor.z_size, actor.num_mixture
    for key, want in (("dec_rnn_size", hidden), ("z_size", z_size), ("num_mixture", m)):
        got = getattr(cfg, key)
        if got != want:
            raise InputError(
                f"--actor-init: the model has {key}={got} but the actor needs {key}={want} "
                "(set the matching DDPG option or pick another model)"
            )
    cell = dec.cell
    checks = (("decoder.init.weight", dec.init.weight, (2 * hidden, z_size)),
              ("decoder.cell.weight_ih", cell.weight_ih, (STROKE_DIM + z_size, 4 * hidden)),
              ("decoder.cell.weight_hh", cell.weight_hh, (hidden, 4 * hidden)),
              ("decoder.output.weight", dec.output.weight, (3 + 6 * m, hidden)))
    for name, t, shape in checks:
        if tuple(t.shape) != shape:
            raise InputError(f"--actor-init: {name} has shape {tuple(t.shape)}, the actor "
                             f"needs {shape}")
    n_out = 3 + 3 * m  # split_output layout: pen(3), π, μx, μy, log σx, log σy, ρ
    with torch.no_grad():
        c = actor.cell
        c.w_init.copy_(dec.init.weight.t())
        c.b_init.copy_(dec.init.bias)
        c.w_gates.copy_(torch.cat((cell.weight_ih, cell.weight_hh), 0))
        b = cell.bias.detach().clone() if cell.bias is not None else torch.zeros(4 * hidden)
        b[2 * hidden : 3 * hidden] += float(cell.forget_bias)
        c.b_gates.copy_(b)
        actor.w_out.copy_(dec.output.weight[:n_out].t())
        actor.b_out.copy_(dec.output.bias[:n_out])
        actor.offset_scale.fill_(float(cfg.scale_factor) / float(max_offset))


class FlopCount(NamedTuple):
    """Matmul FLOPs (2·M·N·K per product) of one update."""

    performed: int
    """What :meth:`DDPGAgent.compute_gradients` actually multiplies."""
    textbook: int
    """What a plain autograd update (separate passes, full input gradients) multiplies."""


def matmul_flops_per_update(obs_dim: int, config: DDPGConfig) -> FlopCount:
    """Matmul FLOPs of one :meth:`DDPGAgent.update` at batch ``config.batch_size``."""
    b, h, m = config.batch_size, config.dec_rnn_size, config.num_mixture
    z, s, a, o = obs_dim - STROKE_DIM, STROKE_DIM, ACTION_DIM, 3 + 3 * config.num_mixture
    actor = z * 2 * h + (s + z + h) * 4 * h + h * o
    critic = z * 2 * h + (s + z + a + h) * 4 * h + h
    # textbook: forward = 1 product per layer; backward = input grad + weight grad of the
    # trained net; the actor loss also back-propagates the critic's full input gradient
    critic_in_grad = (s + z + a + h) * 4 * h + 4 * h * h + h
    textbook = (actor + critic  # targets
                + critic + critic + critic_in_grad  # critic loss: fwd, weight grads, input grads
                + actor + critic + critic_in_grad  # actor loss: fwd through both, back via Q
                + actor + (s + z + h) * 4 * h + 4 * h * h + h * o)  # actor weight + input grads
    performed = (
        actor + critic  # targets
        + actor  # μ(s)
        + z * 2 * h + (s + z + h) * 4 * h  # critic, shared part (B rows)
        + 2 * (a * 4 * h + h)  # critic action part and head (2B rows)
        + h + (s + z + a + h) * 4 * h + 4 * h * h + z * 2 * h  # critic weight grads, dh0
        + 4 * h * a  # ∂Q/∂a
        + 2 * h * o + (s + z + h) * 4 * h + 4 * h * h + z * 2 * h  # actor backward
    )
    del m
    return FlopCount(2 * b * performed, 2 * b * textbook)
