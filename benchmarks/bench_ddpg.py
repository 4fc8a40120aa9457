"""DDPG update speed at the paper's sizes (batch 64, LSTM 512, z 128), side by side.

Measures in one run, per thread count:

* the machine's float32 matmul peak (a 1024³ ``torch.mm``, best of several),
* a plain PyTorch DDPG update (``nn`` modules + autograd + ``torch.optim.Adam``, the usual
  way to write Algorithm 1) on the same actor/critic shapes,
* Vinci's update (``DDPGAgent.update``: one autograd backward over the split critic
  product, fused Adam, ``_foreach_lerp_`` targets),

and reports ms per update and FLOP rates as fractions of the peak. Vinci's update is also
split into its two parts, timed alone in the same run: the gradients (``compute_gradients``,
all the matmuls) and the memory-bound parameter pass (both fused Adam steps and the soft
target update, which stream every weight, gradient and Adam moment through memory once).
The process keeps freed memory as training does (``device.keep_freed_memory``).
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

from vinci_cli.device import keep_freed_memory
from vinci_cli.rl.config import TrainConfig
from vinci_cli.rl.ddpg import (
    Actor,
    Critic,
    DDPGAgent,
    DDPGConfig,
    matmul_flops_per_update,
    td_target,
)
from vinci_cli.rl.replay import ReplayBuffer

OBS_DIM = 133  # z 128 ⊕ previous stroke 5
BATCH = TrainConfig().batch_size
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
    buf = ReplayBuffer(4096, OBS_DIM, 5, np.random.default_rng(1), BATCH)
    for _ in range(2048):
        buf.add(rng.standard_normal(OBS_DIM), rng.uniform(-1, 1, 5), rng.uniform(-1, 1),
                rng.standard_normal(OBS_DIM), bool(rng.random() < 0.01))
    vinci, plain = DDPGAgent(OBS_DIM, cfg, seed=0), PlainDDPG(cfg)
    for _ in range(3):
        vinci.update(buf.sample())
        plain.update(buf.sample())
    tv, tp, tg, to, peaks = [], [], [], [], []

    def param_pass() -> None:
        vinci.critic_opt.step()
        vinci.actor_opt.step()
        with torch.no_grad():
            torch._foreach_lerp_(vinci._targets, vinci._onlines, cfg.tau)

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
        if len(peaks) < reps // 5 + 1:
            peaks.append(peak_flops(2))
    peak = max(peaks)
    bandwidth = stream_bandwidth()
    flops = matmul_flops_per_update(OBS_DIM, cfg, BATCH)
    v, p = statistics.median(tv), statistics.median(tp)
    g, o = statistics.median(tg), statistics.median(to)
    n_params = sum(p.numel() for p in vinci._onlines)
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
        "textbook_gflop": flops.textbook / 1e9, "performed_gflop": flops.performed / 1e9,
        "plain_frac_peak": flops.textbook / p / peak,
        "vinci_frac_peak_textbook": flops.textbook / v / peak,
        "vinci_frac_peak_performed": flops.performed / v / peak,
    }


def main() -> None:
    keep_freed_memory()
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
        print(f"  parts alone: gradients {r['grad_ms']:.1f} ms "
              f"({r['grad_frac_peak_performed']:.0%} of peak on what they perform) + "
              f"Adam and soft updates {r['param_pass_ms']:.1f} ms over {r['params']:,} "
              f"parameters ({r['param_pass_gbps']:.1f} GB/s; stream a+b: "
              f"{r['stream_gbps']:.1f} GB/s)")
        print(f"  roofline (performed FLOPs at peak + the parameter pass at stream bandwidth): "
              f"at most {r['roofline_frac_peak_textbook']:.0%} of peak on the textbook count")


if __name__ == "__main__":
    main()
