"""The replay buffer of DDPG (Lillicrap et al. 2015, Algorithm 1: "store transition
(s_t, a_t, r_t, s_{t+1}) in R; sample a random minibatch of N transitions from R")."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor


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
