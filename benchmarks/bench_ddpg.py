"""DDPG update speed at the paper's sizes (batch 64, LSTM 512, z 128), side by side.

Measures in one run, per thread count:

* the machine's float32 matmul peak (a 1024³ ``torch.mm``, best of several),
* a plain PyTorch DDPG update (``nn`` modules + autograd + ``torch.optim.Adam``, the usual
  way to write Algorithm 1) on the same actor/critic shapes,
* Vinci's update (``DDPGAgent.update``: flat buffers, fused Adam, hand-written backward),

and reports ms per update and FLOP rates as fractions of the peak. Vinci's update is also
split into its two parts, timed alone in the same run: the gradients (``compute_gradients``,
all the matmuls) and the memory-bound parameter pass (both fused Adam steps and both soft
target updates, which stream every weight, gradient and Adam moment through memory once).
Two FLOP counts are given: the *textbook* count of a plain update (what both
implementations accomplish, so ``textbook / time`` compares them on the same work) and what
Vinci's update *performs*.
The timings alternate between the implementations so that load from other processes hits
both alike; medians are reported.

    python benchmarks/bench_ddpg.py [--threads 1 2] [--reps 30]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import torch

from vinci_cli.rl.ddpg import (
    Actor,
    Critic,
    DDPGAgent,
    DDPGConfig,
    ReplayBuffer,
    matmul_flops_per_update,
    td_target,
)

OBS_DIM = 133  # z 128 ⊕ previous stroke 5
PARAM_PASS_BYTES = 4 * (7 + 3)
"""float32 bytes per parameter the parameter pass moves: Adam reads p, g, m, v and writes
p, m, v; the soft update reads θ, θ' and writes θ'."""


class PlainDDPG:
    """The textbook PyTorch implementation: autograd, one Adam per net, foreach soft update."""

    def __init__(self, cfg: DDPGConfig) -> None:
        gen = torch.Generator().manual_seed(0)
        z = OBS_DIM - 5
        self.cfg = cfg
        self.actor, self.critic = Actor(z, cfg, gen), Critic(z, cfg, gen)
        self.actor_t, self.critic_t = Actor(z, cfg, gen), Critic(z, cfg, gen)
        self.actor_t.load_state_dict(self.actor.state_dict())
        self.critic_t.load_state_dict(self.critic.state_dict())
        self.actor_t.requires_grad_(False)
        self.critic_t.requires_grad_(False)
        self.opt_a = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr)
        self.opt_c = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr)
        self.targets = [*self.actor_t.parameters(), *self.critic_t.parameters()]
        self.onlines = [*self.actor.parameters(), *self.critic.parameters()]

    def update(self, batch) -> None:
        obs, act, rew, nobs, done = batch
        with torch.no_grad():
            y = td_target(rew, done, self.critic_t(nobs, self.actor_t(nobs)), self.cfg.gamma)
        critic_loss = ((self.critic(obs, act) - y) ** 2).mean()
        self.opt_c.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.opt_c.step()
        actor_loss = -self.critic(obs, self.actor(obs)).mean()
        self.opt_a.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.opt_a.step()
        with torch.no_grad():
            torch._foreach_lerp_(self.targets, self.onlines, self.cfg.tau)


class SameAlgebraDDPG:
    """Autograd with the hand path's algebra: the critic's first product split into state
    and action parts (the state part and h0 computed once for Q(s, a) and Q(s, mu(s))), one
    ``torch.autograd.grad`` over both losses (the actor's half sees the critic's weights
    detached, so each loss reaches only its own network), fused Adam, ``lerp_`` targets."""

    def __init__(self, cfg: DDPGConfig) -> None:
        gen = torch.Generator().manual_seed(0)
        z = OBS_DIM - 5
        self.cfg, self.z = cfg, z
        self.actor, self.critic = Actor(z, cfg, gen), Critic(z, cfg, gen)
        self.actor_t, self.critic_t = Actor(z, cfg, gen), Critic(z, cfg, gen)
        self.actor_t.load_state_dict(self.actor.state_dict())
        self.critic_t.load_state_dict(self.critic.state_dict())
        self.actor_t.requires_grad_(False)
        self.critic_t.requires_grad_(False)
        self.pa, self.pc = list(self.actor.parameters()), list(self.critic.parameters())
        self.opt_a = torch.optim.Adam(self.pa, lr=cfg.actor_lr, fused=True)
        self.opt_c = torch.optim.Adam(self.pc, lr=cfg.critic_lr, fused=True)
        self.targets = [*self.actor_t.parameters(), *self.critic_t.parameters()]
        self.onlines = [*self.pa, *self.pc]

    def _actor(self, obs):
        a = self.actor
        z, prev = obs[:, : self.z], obs[:, self.z :]
        out = torch.addmm(a.b_out, a.cell(z, torch.cat((prev, z), 1)), a.w_out)
        m = a.num_mixture
        j = out[:, 3 : 3 + m].argmax(1)
        mu = out[:, 3 + m :].view(-1, 2, m).gather(2, j.view(-1, 1, 1).expand(-1, 2, 1))
        u = a.offset_scale * mu.squeeze(2)
        return torch.cat((torch.tanh(u), 2.0 * torch.softmax(out[:, :3], 1) - 1.0), 1), u

    def _critic_pair(self, obs, act, a_pi):
        from vinci_cli.model.lstm import lstm_update

        c, b = self.critic.cell, obs.shape[0]
        h = c.hidden
        z, prev = obs[:, : self.z], obs[:, self.z :]
        hc = torch.tanh(torch.addmm(c.b_init, z, c.w_init))
        h0, c0 = hc.split(h, 1)
        w_s, w_a, w_h = c.w_gates.split([5 + self.z, 5, h], 0)
        shared = torch.addmm(c.b_gates, torch.cat((prev, z), 1), w_s).addmm(h0, w_h)
        gates = torch.cat((torch.addmm(shared, act, w_a),
                           torch.addmm(shared.detach(), a_pi, w_a.detach())), 0)
        h1 = lstm_update(gates, torch.cat((c0, c0.detach()), 0), 0.0).h
        cr = self.critic
        q = torch.addmm(cr.b_out, h1[:b], cr.w_out).squeeze(1)
        q_pi = torch.addmm(cr.b_out.detach(), h1[b:], cr.w_out.detach()).squeeze(1)
        return q, q_pi

    def update(self, batch) -> None:
        obs, act, rew, nobs, done = batch
        cfg = self.cfg
        with torch.no_grad():
            y = td_target(rew, done, self.critic_t(nobs, self.actor_t(nobs)), cfg.gamma)
        a_pi, u = self._actor(obs)
        q, q_pi = self._critic_pair(obs, act, a_pi)
        loss = ((q - y) ** 2).mean() - q_pi.mean() + cfg.offset_l2 * (u * u).sum(1).mean()
        for p, g in zip(self.pc + self.pa, torch.autograd.grad(loss, self.pc + self.pa),
                        strict=True):
            p.grad = g
        self.opt_c.step()
        self.opt_a.step()
        with torch.no_grad():
            torch._foreach_lerp_(self.targets, self.onlines, cfg.tau)


def peak_flops(reps: int = 5) -> float:
    a, b = torch.randn(1024, 1024), torch.randn(1024, 1024)
    for _ in range(2):
        torch.mm(a, b)
    best = 0.0
    for _ in range(reps):
        t = time.perf_counter()
        torch.mm(a, b)
        best = max(best, 2 * 1024**3 / (time.perf_counter() - t))
    return best


def stream_bandwidth(n: int = 16 * 2**20, reps: int = 5) -> float:
    """Best bytes/s of ``c = a + b`` over float32 arrays far larger than the caches."""
    a, b, c = torch.ones(n), torch.ones(n), torch.empty(n)
    torch.add(a, b, out=c)
    best = 0.0
    for _ in range(reps):
        t = time.perf_counter()
        torch.add(a, b, out=c)
        best = max(best, 12 * n / (time.perf_counter() - t))
    return best


def measure(threads: int, reps: int) -> dict[str, float]:
    torch.set_num_threads(threads)
    cfg = DDPGConfig()
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(4096, OBS_DIM, 5, np.random.default_rng(1), cfg.batch_size)
    for _ in range(2048):
        buf.add(rng.standard_normal(OBS_DIM), rng.uniform(-1, 1, 5), rng.uniform(-1, 1),
                rng.standard_normal(OBS_DIM), bool(rng.random() < 0.01))
    vinci, plain, same = DDPGAgent(OBS_DIM, cfg, seed=0), PlainDDPG(cfg), SameAlgebraDDPG(cfg)
    for _ in range(3):
        vinci.update(buf.sample())
        plain.update(buf.sample())
        same.update(buf.sample())
    tv, tp, tg, to, ts, peaks = [], [], [], [], [], []

    def param_pass() -> None:
        with torch.no_grad():
            vinci.critic_opt.step()
            vinci.actor_opt.step()
            vinci.actor_target_flat.lerp_(vinci.actor_flat, cfg.tau)
            vinci.critic_target_flat.lerp_(vinci.critic_flat, cfg.tau)

    for _ in range(reps):
        batch = buf.sample()
        t = time.perf_counter()
        vinci.update(batch)
        tv.append(time.perf_counter() - t)
        t = time.perf_counter()
        vinci.compute_gradients(batch)
        tg.append(time.perf_counter() - t)
        t = time.perf_counter()
        param_pass()
        to.append(time.perf_counter() - t)
        t = time.perf_counter()
        plain.update(batch)
        tp.append(time.perf_counter() - t)
        t = time.perf_counter()
        same.update(batch)
        ts.append(time.perf_counter() - t)
        if len(peaks) < reps // 5 + 1:
            peaks.append(peak_flops(2))
    peak = max(peaks)
    bandwidth = stream_bandwidth()
    flops = matmul_flops_per_update(OBS_DIM, cfg)
    v, p = statistics.median(tv), statistics.median(tp)
    g, o = statistics.median(tg), statistics.median(to)
    n_params = vinci.actor_flat.numel() + vinci.critic_flat.numel()
    return {
        "grad_ms": g * 1e3, "param_pass_ms": o * 1e3, "params": n_params,
        "grad_frac_peak_performed": flops.performed / g / peak,
        "param_pass_gbps": n_params * PARAM_PASS_BYTES / o / 1e9,
        "stream_gbps": bandwidth / 1e9,
        # a roofline: every performed FLOP at the matmul peak plus the parameter pass at the
        # measured bandwidth; the textbook FLOPs over that time is the best fraction possible
        "roofline_frac_peak_textbook": flops.textbook / peak / (
            flops.performed / peak + n_params * PARAM_PASS_BYTES / bandwidth),
        "threads": threads, "peak_gflops": peak / 1e9,
        "vinci_ms": v * 1e3, "plain_ms": p * 1e3, "speedup": p / v,
        "same_algebra_ms": statistics.median(ts) * 1e3,
        "same_algebra_over_hand": statistics.median(ts) / v,
        "textbook_gflop": flops.textbook / 1e9, "performed_gflop": flops.performed / 1e9,
        "plain_frac_peak": flops.textbook / p / peak,
        "vinci_frac_peak_textbook": flops.textbook / v / peak,
        "vinci_frac_peak_performed": flops.performed / v / peak,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--reps", type=int, default=30)
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    args = ap.parse_args()
    results = [measure(t, args.reps) for t in args.threads]
    if args.json:
        print(json.dumps(results, indent=2))
        return
    print("DDPG update, batch 64, LSTM 512, z 128 (median of", args.reps, "alternating reps)")
    for r in results:
        print(f"threads {r['threads']}: peak {r['peak_gflops']:.0f} GFLOP/s | "
              f"plain PyTorch {r['plain_ms']:.1f} ms ({r['plain_frac_peak']:.0%} of peak) | "
              f"Vinci {r['vinci_ms']:.1f} ms ({r['speedup']:.2f}x faster; "
              f"{r['vinci_frac_peak_textbook']:.0%} of peak on the textbook "
              f"{r['textbook_gflop']:.2f} GFLOP, {r['vinci_frac_peak_performed']:.0%} on the "
              f"{r['performed_gflop']:.2f} GFLOP it performs)")
        print(f"  autograd with the same algebra: {r['same_algebra_ms']:.1f} ms "
              f"({r['same_algebra_over_hand']:.2f}x the hand-written update)")
        print(f"  parts alone: gradients {r['grad_ms']:.1f} ms "
              f"({r['grad_frac_peak_performed']:.0%} of peak on what they perform) + "
              f"Adam and soft updates {r['param_pass_ms']:.1f} ms over {r['params']:,} "
              f"parameters ({r['param_pass_gbps']:.1f} GB/s; stream a+b: "
              f"{r['stream_gbps']:.1f} GB/s)")
        print(f"  roofline (performed FLOPs at peak + the parameter pass at stream bandwidth): "
              f"at most {r['roofline_frac_peak_textbook']:.0%} of peak on the textbook count")


if __name__ == "__main__":
    main()
