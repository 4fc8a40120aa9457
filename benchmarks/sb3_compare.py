"""Stable-Baselines3 DDPG vs Vinci's trainer on the same env, side by side in one run.

Both train on ``vinci/Sketch-v0`` built from the same resolved ``[env]`` (as
``vinci train --reward R --episodes N --seed S [--config FILE] [--model M]`` resolves it:
defaults < the reward's preset < ``--config`` < those flags; for ``black-pixels`` the preset's
whole-pixel offsets and per-step score changes), with the same episode budget, seed, batch
(64), τ (0.01), γ (0.99), replay warm-up, per-step updates and OU noise (θ 0.15, dt 1; σ per
action value as Vinci's, so the preset's offset σ 0.016 too), on one torch thread each.
Network sizes are matched in parameters: Vinci's actor and critic are Sketch-RNN decoder
steps (z → LSTM-512 state, LSTM-512 cell, head; about 1.5 M parameters each), SB3's are MLPs
with two hidden layers of 1024 (about 1.2 M each). SB3 has one learning rate for both
networks; it gets its default 1e-3. Vinci's actor-loss terms (``offset_l2``) have no SB3
counterpart. SB3's noise follows Vinci's σ schedule (linear from ``noise_sigma`` to
``noise_final_sigma``, set at each episode start by a callback), and ``--config`` applies to
both. Reported: wall time, the first episode whose final reward reaches 0.9, the last
episode's final reward, the greedy (noise-free) episode of the last actor after training,
and for Vinci also its best periodic greedy evaluation (the run's ``best`` checkpoint).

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
from typing import Any

import numpy as np
import torch

from vinci_cli.rl.config import RunConfig, file_layer, flag_layer, resolve
from vinci_cli.rl.noise import noise_sigma_at, noise_sigmas
from vinci_cli.rl.trainer import load_agent, make_env, reward_name, train


def run_config(reward: str, episodes: int, seed: int, model: str | None,
               config_file: Path | None) -> tuple[RunConfig, list[str]]:
    """The run ``vinci train`` would train with these flags (``--threads 1 --device cpu``)
    and ``--config``, and the notes of reading the file."""
    notes: list[str] = []
    layers = [file_layer(config_file, notes)] if config_file is not None else []
    flags = flag_layer({"env": {"reward": reward, "model": model},
                        "train": {"episodes": episodes, "seed": seed, "threads": 1,
                                  "device": "cpu"}})
    return resolve([*layers, flags]), notes


def run_sb3(reward: str, episodes: int, seed: int, model: str | None,
            config_file: Path | None) -> dict:
    """SB3 on the run of :func:`run_config` (the arguments, not the config, cross to a
    ``--parallel`` worker: a RunConfig holds read-only mappings, which do not pickle)."""
    from stable_baselines3 import DDPG
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

    cfg, _ = run_config(reward, episodes, seed, model, config_file)
    d, t = cfg.ddpg, cfg.train
    torch.set_num_threads(1)
    env = make_env(cfg)  # Vinci's env, from the same resolved [env] as Vinci's trainer's
    finals: list[float] = []
    # Vinci's noise process (noise.make_noise): OU restarted at μ each episode, or Gaussian
    if d.noise == "ou":
        mu = np.full(5, d.noise_mu)
        noise: Any = OrnsteinUhlenbeckActionNoise(mu, noise_sigmas(d), theta=d.noise_theta,
                                                  dt=1.0, initial_noise=mu)
    else:
        noise = NormalActionNoise(np.zeros(5), noise_sigmas(d))

    class Finals(BaseCallback):
        def _on_step(self) -> bool:
            if self.locals["dones"][0]:
                # the sketch's score (with reward_mode "delta" the reward is its change)
                info = self.locals["infos"][0]
                finals.append(float(info.get("score", self.locals["rewards"][0])))
                # the same σ schedule as Vinci's trainer, for the next episode
                noise._sigma = noise_sigmas(d, noise_sigma_at(d, len(finals), episodes))
            return True

    algo = DDPG("MlpPolicy", env, learning_rate=1e-3, buffer_size=t.buffer_size,
                 learning_starts=t.learning_starts, batch_size=t.batch_size, tau=d.tau,
                 gamma=d.gamma, train_freq=t.train_freq, gradient_steps=t.gradient_steps,
                 action_noise=noise, seed=t.seed, device="cpu",
                 policy_kwargs={"net_arch": [1024, 1024]})
    n_params = sum(p.numel() for p in algo.actor.parameters())
    t0 = time.perf_counter()
    algo.learn(total_timesteps=episodes * cfg.env.max_strokes, callback=Finals())
    wall = time.perf_counter() - t0
    obs, _ = env.reset(seed=t.seed)
    while True:
        action, _ = algo.predict(obs, deterministic=True)
        obs, r, term, trunc, info = env.step(action)
        if term or trunc:
            r = info.get("score", r)
            break
    env.close()
    first = next((i + 1 for i, r_ in enumerate(finals) if r_ >= t.threshold), None)
    return {"impl": "sb3", "wall_s": round(wall, 1), "episodes": len(finals),
            "episodes_to_0.9": first, "final_reward": finals[-1] if finals else None,
            "eval_reward": float(r), "best_eval_reward": None, "actor_params": n_params}


def run_vinci(runs: Path, reward: str, episodes: int, seed: int, model: str | None,
              config_file: Path | None) -> dict:
    """Vinci's trainer on the run of :func:`run_config`, under ``runs``."""
    cfg, _ = run_config(reward, episodes, seed, model, config_file)
    run_dir = runs / f"vinci-{reward_name(cfg)}-seed{cfg.train.seed}-{int(time.time())}"
    t0 = time.perf_counter()
    s = train(cfg, run_dir)
    wall = time.perf_counter() - t0
    n_params = sum(p.numel() for p in load_agent(run_dir).ddpg.actor.parameters())
    return {"impl": "vinci", "wall_s": round(wall, 1), "episodes": s.episodes,
            "episodes_to_0.9": s.episodes_to_threshold, "final_reward": s.final_reward,
            "eval_reward": s.final_eval_reward, "best_eval_reward": s.eval_reward,
            "best_eval_episode": s.best_eval_episode, "actor_params": n_params}


def _num(x: float | None) -> str:
    return "—" if x is None else f"{x:+.3f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reward", default="black-pixels")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--model", default=None, help="encoder model of the env (default model)")
    ap.add_argument("--runs", type=Path, default=Path("runs/sb3-compare"))
    ap.add_argument("--config", type=Path, default=None,
                    help="TOML with [env], [ddpg], [train] tables for both (as vinci train "
                    "--config)")
    ap.add_argument("--parallel", action="store_true", help="run both at the same time")
    args = ap.parse_args()
    torch.set_num_threads(1)
    cfg, notes = run_config(args.reward, args.episodes, args.seed, args.model, args.config)
    for note in [*notes, *cfg.notes()]:
        print(f"note: {note}", flush=True)
    print(json.dumps({"config": cfg.to_dict()}), flush=True)
    spec = (args.reward, args.episodes, args.seed, args.model, args.config)
    v_args = (args.runs, *spec)
    s_args = spec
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
    print("| impl | wall s | episodes to 0.9 | last final reward | greedy eval (last actor) | "
          "best greedy eval | actor params |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in (vinci, sb3):
        print(f"| {r['impl']} | {r['wall_s']} | {r['episodes_to_0.9'] or 'never'} | "
              f"{_num(r['final_reward'])} | {_num(r['eval_reward'])} | "
              f"{_num(r['best_eval_reward'])} | {r['actor_params']:,} |")
    print(f"wall-time ratio SB3 / Vinci: {sb3['wall_s'] / vinci['wall_s']:.2f}")


if __name__ == "__main__":
    main()
