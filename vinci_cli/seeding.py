"""Seeds → random generators. Nothing in Vinci uses the global numpy or torch state."""

from __future__ import annotations

import numpy as np
import torch


def make_rng(seed: int | np.random.Generator | None) -> np.random.Generator:
    """A numpy Generator from a seed (or the generator itself, passed through)."""
    if isinstance(seed, np.random.Generator):
        return seed
    return np.random.default_rng(seed)


def torch_generator(seed: int | None, device: torch.device | str = "cpu") -> torch.Generator:
    """A torch Generator on ``device``, seeded (fresh entropy when ``seed`` is None)."""
    gen = torch.Generator(device=device)
    if seed is None:
        gen.seed()
    else:
        gen.manual_seed(int(seed))
    return gen


def derive_seed(*keys: int) -> int:
    """A 63-bit seed for the stream named by ``keys`` (e.g. ``run seed, stream, episode``).

    ``SeedSequence`` hashes the keys, so nearby keys give unrelated streams, and the same keys
    always give the same seed: every random stream of a run derives from its one ``--seed``.
    """
    if not keys:
        raise ValueError("derive_seed needs at least one key")
    state = np.random.SeedSequence([int(k) for k in keys]).generate_state(1, np.uint64)[0]
    return int(state >> np.uint64(1))
