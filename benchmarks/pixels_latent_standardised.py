"""An experiment on the pixels regression (docs/paper-results.md, "Where the pixels regression
comes from"): ``vinci train --reward pixels --episodes 20`` with the latent half of the
observation standardised per dimension, to test whether its scale is what hinders the agent.

Usage::

    python benchmarks/pixels_latent_standardised.py --stats bank|running --seeds 0 1 2 3 4 \\
        [--runs runs/pix-std] [--threads 2]

``--stats bank``: by the mean and spread of the embedded default's latent bank (its 6,144
codes). ``--stats running``: by Welford running mean and variance of every observation the
process has seen, clipped to ±10, as SB3's ``VecNormalize`` does (shared by the training
and the evaluation environments: an approximation, fine for a yes/no answer). This is not a
Vinci option: the script wraps ``SketchEnv._observation`` in this process only. Each seed
prints ``vinci train``'s summary line; the bar is final and greedy evaluation ≥ 0.9.
Measured 2026-12-24: bank 1 of 3 (stopped; with the bank of fresh τ 0.4 drawings of seed 31,
the default's before stage 3), running 3 of 5 — neither fixes it, while ``[env] encoder =
"none"`` reaches 5 of 5.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

import vinci_cli.rl.env as env_module
from vinci_cli.cli import app
from vinci_cli.model.store import load_model


def standardiser(stats: str):
    """A function mapping a latent (float32) to its standardised value."""
    if stats == "bank":
        codes = load_model("default").latents.codes.astype(np.float64)
        mean, std = codes.mean(0), codes.std(0) + 1e-6
        return lambda z: (z - mean) / std
    state = {"n": 0, "mean": 0.0, "m2": 0.0}

    def running(z: np.ndarray) -> np.ndarray:
        state["n"] += 1
        d = z - state["mean"]
        state["mean"] = state["mean"] + d / state["n"]
        state["m2"] = state["m2"] + d * (z - state["mean"])
        if state["n"] < 2:
            return np.zeros_like(z)
        var = state["m2"] / (state["n"] - 1)
        return np.clip((z - state["mean"]) / np.sqrt(var + 1e-8), -10.0, 10.0)

    return running


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--stats", choices=["bank", "running"], required=True)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--runs", type=Path, default=Path("runs/pix-std"))
    ap.add_argument("--episodes", type=int, default=20, help="the paper's 20; fewer to smoke-test")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    original = env_module.SketchEnv._observation
    for seed in args.seeds:
        scale = standardiser(args.stats)  # fresh statistics for every seed's run

        def observation(self, scale=scale):
            obs = original(self).copy()
            obs[:-5] = scale(obs[:-5].astype(np.float64)).astype(np.float32)
            return obs

        env_module.SketchEnv._observation = observation
        app(["train", "--reward", "pixels", "--episodes", str(args.episodes), "--seed", str(seed),
             "--threads", str(args.threads),
             "--run-dir", str(args.runs / f"{args.stats}-{seed}")], standalone_mode=False)
    env_module.SketchEnv._observation = original


if __name__ == "__main__":
    main()
