"""Exploration noise of DDPG: Ornstein–Uhlenbeck (Lillicrap et al. 2015, §7) or Gaussian,
and the σ schedule (a linear decay, the offsets' σ in proportion to the pen values')."""

from __future__ import annotations

import numpy as np

from vinci_cli.rl.ddpg import ACTION_DIM, DDPGConfig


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
