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

Both losses are differentiated by autograd in one backward pass (see :class:`DDPGAgent`):
the critic's first product is split into a state part and an action part, so the state part
and ``h0`` are computed once for ``Q(s, a)`` and ``Q(s, μ(s))``, and the actor's half sees the
critic's weights detached, so each loss reaches only its own network. Adam is PyTorch's fused
kernel and the soft update one ``_foreach_lerp_``. A hand-written backward was 1.12× faster
(docs/ddpg.md, benchmarks/bench_ddpg.py), too little for its 200 lines.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, fields
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor, nn

from vinci_cli.errors import FieldError, InputError, ModelFormatError, TrainingError
from vinci_cli.model.classes import bind_mean_class
from vinci_cli.model.lstm import lstm_update
from vinci_cli.rl.replay import Batch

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
    anchor_weight: float = 0.0
    """Weight of ``mean‖μ(s) − μ₀(s)‖²`` in the actor loss, μ₀ the actor as initialised
    (frozen): the policy-side twin of the env's ``prior_weight`` (not in the paper; like
    TD3+BC's behaviour term, Fujimoto & Gu 2021). An actor started from a drawer otherwise
    follows the untrained critic's first gradients away from drawing within tens of
    episodes (docs/creativity.md); 0: off."""
    grad_clip: float | None = None
    """Max gradient norm per network (None: no clipping, as in Lillicrap et al.); a guard
    for high learning rates such as the paper's."""
    pen_end_bias: float = -4.0
    """Initial bias of the actor's pen-end logit: with an untrained actor the episode-ending
    pen value would win a third of the time; this makes the start policy draw full episodes
    while leaving ending learnable."""
    actor: str = "decoder"
    """``decoder`` (the paper's): one Sketch-RNN decoder step whose state starts from the
    observed latent z. ``head``: the decoder's MDN head on the observed decoder state (the
    env's ``encoder="drawer"``) plus a residual layer that starts at zero, so that an
    actor initialised from a drawer *is* that drawer's greedy next stroke; the paper's
    actor, initialised the same way, repeats one stroke (docs/creativity.md)."""
    offset_scale: float = 1.0
    """Actor offset = tanh(offset_scale · μ). With ``actor_init`` it becomes the model's
    scale_factor / max_offset so small strokes match the pretrained decoder's pixels."""

    def __post_init__(self) -> None:
        for name in ("actor_lr", "critic_lr", "dec_rnn_size", "num_mixture", "offset_scale"):
            value = getattr(self, name)
            if value <= 0:
                raise FieldError("ddpg", name, f"must be > 0, got {value}")
        if not 0.0 <= self.gamma <= 1.0:
            raise FieldError("ddpg", "gamma", f"must be in [0, 1], got {self.gamma}")
        if not 0.0 < self.tau <= 1.0:
            raise FieldError("ddpg", "tau", f"must be in (0, 1], got {self.tau}")
        if self.actor not in ("decoder", "head"):
            raise FieldError("ddpg", "actor", f"must be decoder or head, got {self.actor!r}")
        if self.noise not in ("ou", "gaussian"):
            raise FieldError("ddpg", "noise", f"unknown noise {self.noise!r} (use ou or gaussian)")
        for name in ("offset_l2", "offset_l2_free", "anchor_weight", "noise_sigma",
                     "noise_offset_sigma", "noise_final_sigma", "actor_weight_decay",
                     "critic_weight_decay"):
            value = getattr(self, name)
            if value is not None and value < 0:
                raise FieldError("ddpg", name, f"must be >= 0, got {value}")
        if self.grad_clip is not None and self.grad_clip <= 0:
            raise FieldError("ddpg", "grad_clip", f"must be > 0, got {self.grad_clip}")

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


# ---------------------------------------------------------------- networks


def _uniform(shape: tuple[int, ...], bound: float, gen: torch.Generator) -> Tensor:
    return (torch.rand(shape, generator=gen) * 2.0 - 1.0) * bound


class _DecoderCell(nn.Module):
    """One Sketch-RNN decoder step from a z-initialised state: ``h1 = LSTM([x, z], tanh(Wz+b))``.

    Weights are stored as ``(in, out)`` so each step is ``addmm``; the layout is Sketch-RNN's
    (:func:`vinci_cli.model.lstm.lstm_update`): gates in TensorFlow order ``i, j, f, o`` and
    the forget bias (1.0) folded into the bias of the ``f`` block.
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
        return lstm_update(gates, c0, 0.0).h  # the forget bias is folded into b_gates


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
        _add_stroke_head(self, hidden, config, gen)

    def forward(self, obs: Tensor) -> Tensor:
        return self.act_and_preact(obs)[0]

    def act_and_preact(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        """The action and the offsets before the tanh, ``u = k·μ[j]`` (what ``offset_l2``
        penalises)."""
        z, prev = obs[:, : self.z_size], obs[:, self.z_size :]
        out = torch.addmm(self.b_out, self.cell(z, torch.cat((prev, z), dim=1)), self.w_out)
        return _greedy_stroke(out, self.num_mixture, self.offset_scale)


def _add_stroke_head(net: nn.Module, hidden: int, config: DDPGConfig,
                     gen: torch.Generator) -> None:
    """The MDN rows a deterministic stroke needs, ``w_out``/``b_out`` (pen-end logit biased
    by ``pen_end_bias``), and the offset squash ``offset_scale``: shared by both actors."""
    m = config.num_mixture
    bh = 1.0 / math.sqrt(hidden)
    net.w_out = nn.Parameter(_uniform((hidden, 3 + 3 * m), bh, gen))
    b = _uniform((3 + 3 * m,), bh, gen)
    b[2] += config.pen_end_bias
    net.b_out = nn.Parameter(b)
    net.register_buffer("offset_scale", torch.tensor(float(config.offset_scale)))


def _greedy_stroke(out: Tensor, m: int, offset_scale: Tensor) -> tuple[Tensor, Tensor]:
    """A deterministic stroke from MDN rows ``[pen (3) | π (M) | μx (M) | μy (M)]``: the
    means of the most probable component, squashed (``tanh(k·μ)``), and the pen
    probabilities mapped to [-1, 1]; also the pre-tanh offsets ``u = k·μ``."""
    j = out[:, 3 : 3 + m].argmax(dim=1)
    mu = out[:, 3 + m :].view(-1, 2, m).gather(2, j.view(-1, 1, 1).expand(-1, 2, 1))
    u = offset_scale * mu.squeeze(2)
    return torch.cat((torch.tanh(u), 2.0 * torch.softmax(out[:, :3], 1) - 1.0), 1), u


class HeadActor(nn.Module):
    """μ(s) on an observed decoder state: ``s = h ⊕ previous stroke``, the drawer decoder's
    hidden state after reading the sketch so far (``encoder="drawer"``).

    ``h' = h + W_r s`` (``W_r`` starts at zero), then the MDN head and the same
    deterministic stroke as :class:`Actor`. Initialised from the drawer's head, the actor's
    first policy is the drawer's greedy next stroke (Ha & Eck 2017, eq. 6's most probable
    component) for every state; training moves the head and the residual.
    """

    def __init__(self, z_size: int, config: DDPGConfig, gen: torch.Generator) -> None:
        super().__init__()
        self.z_size, m, hidden = z_size, config.num_mixture, config.dec_rnn_size
        if z_size != hidden:
            raise InputError(f"--actor head reads a decoder state of dec_rnn_size={hidden} "
                             f"values, the observation has {z_size} (use the env's "
                             "encoder='drawer' with a drawer of that size)")
        self.num_mixture = m
        self.w_res = nn.Parameter(torch.zeros(z_size + STROKE_DIM, hidden))
        _add_stroke_head(self, hidden, config, gen)

    def forward(self, obs: Tensor) -> Tensor:
        return self.act_and_preact(obs)[0]

    def act_and_preact(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        h = obs[:, : self.z_size].addmm(obs, self.w_res)
        return _greedy_stroke(torch.addmm(self.b_out, h, self.w_out), self.num_mixture,
                              self.offset_scale)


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

    def q_pair(self, obs: Tensor, action: Tensor, policy_action: Tensor) -> tuple[Tensor, Tensor]:
        """``Q(s, a)`` and ``Q(s, μ(s))`` in one pass, the same values as two ``forward`` calls.

        The first product is split by input rows: ``[prev, z]`` and ``h0`` (shared by both)
        are multiplied once, the 5 action rows twice. In ``Q(s, μ(s))`` the critic's weights
        and shared terms are detached, so the actor loss reaches the actor alone, while its
        gradient still flows to ``μ(s)`` through the action rows (∂Q/∂a, 5 columns).
        """
        cell, b = self.cell, obs.shape[0]
        h = cell.hidden
        z, prev = obs[:, : self.z_size], obs[:, self.z_size :]
        h0, c0 = torch.tanh(torch.addmm(cell.b_init, z, cell.w_init)).split(h, 1)
        w_s, w_a, w_h = cell.w_gates.split([STROKE_DIM + self.z_size, ACTION_DIM, h], 0)
        shared = torch.addmm(cell.b_gates, torch.cat((prev, z), 1), w_s).addmm(h0, w_h)
        gates = torch.cat((torch.addmm(shared, action, w_a),
                           torch.addmm(shared.detach(), policy_action, w_a.detach())), 0)
        h1 = lstm_update(gates, torch.cat((c0, c0.detach()), 0), 0.0).h
        q = torch.addmm(self.b_out, h1[:b], self.w_out).squeeze(1)
        q_pi = torch.addmm(self.b_out.detach(), h1[b:], self.w_out.detach()).squeeze(1)
        return q, q_pi


# ---------------------------------------------------------------- the agent


class UpdateResult(NamedTuple):
    actor_loss: float
    critic_loss: float


def _excess(u: Tensor, free: float) -> Tensor:
    """The part of the pre-tanh offsets ``u`` beyond ``±free`` (``u`` itself when free = 0)."""
    return u if free <= 0.0 else u - u.clamp(-free, free)


def td_target(reward: Tensor, done: Tensor, next_q: Tensor, gamma: float) -> Tensor:
    """``y = r + γ (1 − done) Q'(s', μ'(s'))`` (Algorithm 1)."""
    return reward + gamma * (1.0 - done) * next_q


class DDPGAgent:
    """Actor, critic, their targets and optimisers; ``update`` is one Algorithm-1 step.

    Both gradients are taken at the current networks, the critic's before its own step
    (critic and actor step together, as in Lillicrap et al.'s Algorithm 1 and SB3's TD3
    with policy delay 1 read literally), then the targets move. One backward pass serves
    both losses (:meth:`Critic.q_pair`); Adam is the fused kernel over each network's
    parameters and the soft update one ``_foreach_lerp_``.
    """

    def __init__(self, obs_dim: int, config: DDPGConfig, seed: int,
                 device: torch.device | str = "cpu") -> None:
        if obs_dim < STROKE_DIM:
            raise InputError(f"observation size {obs_dim} is too small for z ⊕ stroke")
        # obs_dim == 5 (an env without encoder): z is empty and h0, c0 = tanh(b)
        self.config, self.obs_dim, self.device = config, obs_dim, torch.device(device)
        self.z_size = obs_dim - STROKE_DIM
        gen = torch.Generator().manual_seed(int(seed))
        actor_cls = HeadActor if config.actor == "head" else Actor
        self.actor = actor_cls(self.z_size, config, gen)
        self.critic = Critic(self.z_size, config, gen)
        self.actor_target = actor_cls(self.z_size, config, gen)
        self.critic_target = Critic(self.z_size, config, gen)
        for net in self._nets().values():
            net.to(self.device)
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.actor_target.requires_grad_(False)
        self.critic_target.requires_grad_(False)
        self.actor_anchor: nn.Module | None = None
        if config.anchor_weight > 0:
            self._set_anchor()
        self.actor_params = list(self.actor.parameters())
        self.critic_params = list(self.critic.parameters())
        self._targets = [*self.actor_target.parameters(), *self.critic_target.parameters()]
        self._onlines = [*self.actor_params, *self.critic_params]
        fused = self.device.type in ("cpu", "cuda")
        self.actor_opt = torch.optim.Adam(self.actor_params, lr=config.actor_lr,
                                          weight_decay=config.actor_weight_decay, fused=fused)
        self.critic_opt = torch.optim.Adam(self.critic_params, lr=config.critic_lr,
                                           weight_decay=config.critic_weight_decay, fused=fused)
        self.updates = 0

    def _set_anchor(self) -> None:
        self.actor_anchor = copy.deepcopy(self.actor).requires_grad_(False)

    # -- acting
    @torch.no_grad()
    def act(self, obs: np.ndarray, target: bool = False) -> np.ndarray:
        """The deterministic action μ(s) (or μ'(s)) for one observation, float32 in [-1, 1]."""
        net = self.actor_target if target else self.actor
        x = torch.as_tensor(np.asarray(obs, np.float32), device=self.device).view(1, -1)
        return net(x)[0].cpu().numpy()

    # -- learning
    def losses(self, batch: Batch) -> tuple[Tensor, Tensor]:
        """(critic loss, actor loss) at the current networks, differentiable.

        Critic: ``L = mean (Q(s, a) − y)²`` with ``y`` from the target networks; actor:
        ``J = −mean Q(s, μ(s)) + λ·mean‖max(|u| − free, 0)‖²`` (the deterministic policy
        gradient of Algorithm 1 plus the ``offset_l2`` penalty on the pre-tanh offsets).
        """
        cfg = self.config
        obs, act, rew, nobs, done = (t.to(self.device, non_blocking=True) for t in batch)
        with torch.no_grad():
            next_q = self.critic_target(nobs, self.actor_target(nobs))
            y = td_target(rew, done, next_q, cfg.gamma)
        a_pi, u = self.actor.act_and_preact(obs)
        q, q_pi = self.critic.q_pair(obs, act, a_pi)
        ex = _excess(u, cfg.offset_l2_free)
        actor_loss = -q_pi.mean() + cfg.offset_l2 * (ex * ex).sum(1).mean()
        if self.actor_anchor is not None:
            with torch.no_grad():
                a0 = self.actor_anchor(obs)
            actor_loss = actor_loss + cfg.anchor_weight * ((a_pi - a0) ** 2).sum(1).mean()
        return torch.mean((q - y) ** 2), actor_loss

    def compute_gradients(self, batch: Batch) -> UpdateResult:
        """Both losses' gradients into the parameters' ``.grad`` (one backward pass)."""
        critic_loss, actor_loss = self.losses(batch)
        params = [*self.critic_params, *self.actor_params]
        # the losses reach disjoint networks (q_pair detaches), so one sum gives both
        grads = torch.autograd.grad(critic_loss + actor_loss, params)
        for p, g in zip(params, grads, strict=True):
            p.grad = g
        return UpdateResult(float(actor_loss.detach()), float(critic_loss.detach()))

    def update(self, batch: Batch) -> UpdateResult:
        """One DDPG step: both gradients, clipping, Adam, then ``θ' ← τθ + (1 − τ)θ'``."""
        cfg = self.config
        res = self.compute_gradients(batch)
        if not (math.isfinite(res.actor_loss) and math.isfinite(res.critic_loss)):
            raise TrainingError(
                f"DDPG diverged at update {self.updates + 1} (actor loss {res.actor_loss}, "
                f"critic loss {res.critic_loss}); lower --actor-lr / --critic-lr"
            )
        if cfg.grad_clip is not None:  # a norm clip per network
            nn.utils.clip_grad_norm_(self.critic_params, cfg.grad_clip, foreach=True)
            nn.utils.clip_grad_norm_(self.actor_params, cfg.grad_clip, foreach=True)
        self.critic_opt.step()
        self.actor_opt.step()
        with torch.no_grad():  # Lillicrap et al. (2015), Algorithm 1: θ' ← τθ + (1 − τ)θ'
            torch._foreach_lerp_(self._targets, self._onlines, cfg.tau)
        self.updates += 1
        return res

    # -- state
    def _optimisers(self) -> dict[str, tuple[torch.optim.Optimizer, nn.Module]]:
        return {"actor_opt": (self.actor_opt, self.actor),
                "critic_opt": (self.critic_opt, self.critic)}

    def weight_tensors(self) -> dict[str, Tensor]:
        """The four networks' weights alone (what drawing with the agent needs)."""
        return {f"{prefix}.{k}": v.detach().cpu().clone().contiguous()
                for prefix, net in self._nets().items() for k, v in net.state_dict().items()}

    def state_tensors(self) -> dict[str, Tensor]:
        """Every network weight and Adam moment, flat names → tensors (for safetensors):
        ``actor.cell.w_init`` …, ``actor_opt.cell.w_init.exp_avg`` …"""
        out = self.weight_tensors()
        for prefix, (opt, net) in self._optimisers().items():
            for name, param in net.named_parameters():
                for k, v in opt.state.get(param, {}).items():
                    out[f"{prefix}.{name}.{k}"] = v.detach().cpu().clone().reshape(v.shape)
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
                    v.copy_(src)  # in place: the optimisers keep their parameters
            if weights_only:
                return
            for prefix, (opt, net) in self._optimisers().items():
                for name, param in net.named_parameters():
                    key = f"{prefix}.{name}."
                    state = {k[len(key):]: v.to(param.device).clone()
                             for k, v in tensors.items() if k.startswith(key)}
                    if not state and any(k.startswith(prefix + ".") for k in tensors):
                        raise ModelFormatError(
                            f"checkpoint has no Adam state for {prefix}.{name} (a checkpoint "
                            "of an older Vinci cannot be resumed; its weights still load)")
                    if state:  # Adam keeps the tensors it is given: clones, never aliases
                        opt.state[param] = state

    def _nets(self) -> dict[str, nn.Module]:  # the anchor is re-made from actor_init
        return {"actor": self.actor, "critic": self.critic, "actor_target": self.actor_target,
                "critic_target": self.critic_target}

    # -- initialisation from a pretrained Sketch-RNN
    def init_actor_from(self, model: Any, max_offset: float) -> None:
        """Copy a pretrained Sketch-RNN decoder (z projection, LSTM, MDN head) into the actor.

        Raises :class:`InputError` naming the first tensor whose shape does not match.
        """
        if isinstance(self.actor, HeadActor):
            init_head_from_sketch_rnn(self.actor, model, max_offset)
        else:
            init_actor_from_sketch_rnn(self.actor, model, max_offset)
        self.actor_target.load_state_dict(self.actor.state_dict())
        if self.actor_anchor is not None:
            self._set_anchor()  # the anchor is the pretrained actor


def init_head_from_sketch_rnn(actor: HeadActor, model: Any, max_offset: float) -> None:
    """Copy a Sketch-RNN decoder's MDN head (rows ``pen, π, μx, μy``) into a
    :class:`HeadActor` and set its offset squash to ``scale_factor / max_offset``. The head
    does not depend on the class, so a class-conditional drawer needs no binding."""
    cfg, dec = getattr(model, "config", None), getattr(model, "decoder", None)
    if cfg is None or dec is None:
        raise InputError("--actor-init: the model has no Sketch-RNN decoder to copy")
    m, hidden = actor.num_mixture, actor.w_out.shape[0]
    for key, want in (("dec_rnn_size", hidden), ("num_mixture", m)):
        if getattr(cfg, key) != want:
            raise InputError(f"--actor-init: the model has {key}={getattr(cfg, key)} but the "
                             f"actor needs {key}={want} (set the matching DDPG option)")
    n_out = 3 + 3 * m
    with torch.no_grad():
        actor.w_out.copy_(dec.output.weight[:n_out].t())
        actor.b_out.copy_(dec.output.bias[:n_out])
        actor.w_res.zero_()
        actor.offset_scale.fill_(float(cfg.scale_factor) / float(max_offset))


def init_actor_from_sketch_rnn(actor: Actor, model: Any, max_offset: float) -> None:
    """Copy a conditional Sketch-RNN decoder (``model.sketch_rnn.SketchRNN``) into ``actor``.

    A class-conditional model is bound at its mean class embedding
    (:func:`~vinci_cli.model.classes.bind_mean_class`).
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
    if getattr(cfg, "classes", ()):
        # one policy for every class: the decoder at the centre of the class embeddings
        # (MODEL:CLASS names one class instead)
        model = bind_mean_class(model)
        cfg, dec = model.config, model.decoder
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
            raise FieldError("ddpg", "actor_init", f"{name} has shape {tuple(t.shape)}, the actor "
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
    """What :meth:`DDPGAgent.compute_gradients` multiplies (the split critic product)."""
    textbook: int
    """What a plain autograd update (separate passes, full input gradients) multiplies."""


def matmul_flops_per_update(obs_dim: int, config: DDPGConfig, batch_size: int) -> FlopCount:
    """Matmul FLOPs of one :meth:`DDPGAgent.update` at batch ``batch_size``."""
    b, h, m = batch_size, config.dec_rnn_size, config.num_mixture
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
