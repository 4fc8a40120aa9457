"""Stable-Baselines3 DDPG vs Vinci's trainer on the same env, side by side in one run.

Both train on ``vinci/Sketch-v0`` with the same reward, episode budget, seed, batch (64),
τ (0.01), γ (0.99), replay warm-up, per-step updates and OU noise (σ 0.2, θ 0.15, dt 1),
on one torch thread each. Network sizes are matched in parameters: Vinci's actor and critic
are Sketch-RNN decoder steps (z → LSTM-512 state, LSTM-512 cell, head; about 1.5 M
parameters each), SB3's are MLPs with two hidden layers of 1024 (about 1.2 M each). SB3 has
one learning rate for both networks; it gets its default 1e-3. SB3's OU noise follows
Vinci's σ schedule (linear from ``noise_sigma`` to ``noise_final_sigma``, set at each episode
start by a callback), and both see the same environment options (``--config`` applies to
both). Reported: wall time, the first episode whose final reward reaches 0.9, the last
episode's final reward, and the greedy (noise-free) episode after training.

    nice -n 5 python benchmarks/sb3_compare.py [--reward black-pixels] [--episodes 100] \
        [--config FILE.toml] [--parallel]

``--parallel`` runs the two in separate processes at the same time (one core each), so the
machine's load falls on both alike; without it they run one after the other.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from vinci_cli.rl.ddpg import noise_sigma_at, noise_sigmas
from vinci_cli.rl.trainer import (
    ENV_ID,
    TrainConfig,
    load_toml_config,
    merge_config,
    train,
)


def run_sb3(reward: str, episodes: int, seed: int, env_options: dict, cfg: TrainConfig) -> dict:
    import gymnasium
    from stable_baselines3 import DDPG
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise

    import vinci_cli  # noqa: F401

    d = cfg.ddpg
    torch.set_num_threads(1)
    env = gymnasium.make(ENV_ID, reward=reward, max_strokes=cfg.max_strokes,
                         max_offset=cfg.max_offset, **{**cfg.env_options, **env_options})
    finals: list[float] = []
    noise = OrnsteinUhlenbeckActionNoise(np.zeros(5), noise_sigmas(d),
                                         theta=d.noise_theta, dt=1.0)

    class Finals(BaseCallback):
        def _on_step(self) -> bool:
            if self.locals["dones"][0]:
                # the sketch's score (with reward_mode "delta" the reward is its change)
                info = self.locals["infos"][0]
                finals.append(float(info.get("score", self.locals["rewards"][0])))
                # the same σ schedule as Vinci's trainer, for the next episode
                noise._sigma = noise_sigmas(d, noise_sigma_at(d, len(finals), episodes))
            return True

    model = DDPG("MlpPolicy", env, learning_rate=1e-3, buffer_size=d.buffer_size,
                 learning_starts=d.learning_starts, batch_size=d.batch_size, tau=d.tau,
                 gamma=d.gamma, train_freq=d.train_freq, gradient_steps=d.gradient_steps,
                 action_noise=noise, seed=seed, device="cpu",
                 policy_kwargs={"net_arch": [1024, 1024]})
    n_params = sum(p.numel() for p in model.actor.parameters())
    t0 = time.perf_counter()
    model.learn(total_timesteps=episodes * cfg.max_strokes, callback=Finals())
    wall = time.perf_counter() - t0
    obs, _ = env.reset(seed=seed)
    while True:
        action, _ = model.predict(obs, deterministic=True)
        obs, r, term, trunc, info = env.step(action)
        if term or trunc:
            r = info.get("score", r)
            break
    first = next((i + 1 for i, r_ in enumerate(finals) if r_ >= cfg.threshold), None)
    return {"impl": "sb3", "wall_s": round(wall, 1), "episodes": len(finals),
            "episodes_to_0.9": first, "final_reward": finals[-1] if finals else None,
            "eval_reward": float(r), "actor_params": n_params}


def run_vinci(reward: str, episodes: int, seed: int, env_options: dict, runs: Path,
              base: TrainConfig) -> dict:
    cfg = merge_config(base, {"reward": reward, "episodes": episodes, "seed": seed,
                              "threads": 1, "device": "cpu",
                              "env_options": {**base.env_options, **env_options}}, {})
    run_dir = runs / f"vinci-{reward}-seed{seed}-{int(time.time())}"
    t0 = time.perf_counter()
    s = train(cfg, run_dir)
    wall = time.perf_counter() - t0
    from vinci_cli.rl.trainer import load_agent

    n_params = sum(p.numel() for p in load_agent(run_dir).ddpg.actor.parameters())
    return {"impl": "vinci", "wall_s": round(wall, 1), "episodes": s.episodes,
            "episodes_to_0.9": s.episodes_to_threshold, "final_reward": s.final_reward,
            "eval_reward": s.eval_reward, "actor_params": n_params}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reward", default="black-pixels")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--model", default=None, help="encoder model of the env (default model)")
    ap.add_argument("--runs", type=Path, default=Path("runs/sb3-compare"))
    ap.add_argument("--config", type=Path, default=None,
                    help="TOML of TrainConfig/DDPGConfig fields for both (as vinci train)")
    ap.add_argument("--parallel", action="store_true", help="run both at the same time")
    args = ap.parse_args()
    torch.set_num_threads(1)
    base = load_toml_config(args.config) if args.config else TrainConfig()
    env_options = {"model": args.model} if args.model else {}
    v_args = (args.reward, args.episodes, args.seed, env_options, args.runs, base)
    s_args = (args.reward, args.episodes, args.seed, env_options, base)
    if args.parallel:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(2) as pool:
            v_job = pool.apply_async(run_vinci, v_args)
            s_job = pool.apply_async(run_sb3, s_args)
            vinci, sb3 = v_job.get(), s_job.get()
    else:
        vinci = run_vinci(*v_args)
        print(json.dumps(vinci), flush=True)
        sb3 = run_sb3(*s_args)
    print(json.dumps(vinci), flush=True)
    print(json.dumps(sb3), flush=True)
    print("| impl | wall s | episodes to 0.9 | last final reward | greedy eval | actor params |")
    print("| --- | --- | --- | --- | --- | --- |")
    for r in (vinci, sb3):
        print(f"| {r['impl']} | {r['wall_s']} | {r['episodes_to_0.9'] or 'never'} | "
              f"{r['final_reward']:+.3f} | {r['eval_reward']:+.3f} | {r['actor_params']:,} |")
    print(f"wall-time ratio SB3 / Vinci: {sb3['wall_s'] / vinci['wall_s']:.2f}")


if __name__ == "__main__":
    main()
