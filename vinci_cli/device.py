"""Choosing the torch device from ``--device auto|cpu|cuda``."""

from __future__ import annotations

import torch

from vinci_cli.errors import InputError


def resolve_device(name: str = "auto") -> torch.device:
    """``auto`` → CUDA when available, else CPU; ``cuda`` without a GPU is an InputError."""
    name = name.lower()
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cpu":
        return torch.device("cpu")
    if name.startswith("cuda"):
        if not torch.cuda.is_available():
            raise InputError("--device cuda: no CUDA device is available on this machine")
        return torch.device(name)
    raise InputError(f"--device: unknown device {name!r} (use auto, cpu or cuda)")


# glibc mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3


def keep_freed_memory() -> bool:
    """Let glibc keep freed blocks for reuse instead of returning them to the kernel.

    An autograd update allocates and frees the same few-MB tensors hundreds of times a
    second; glibc serves each with mmap/munmap (or trims the heap), so every update pays
    fresh page faults, and the DDPG update grew from 24 to 29 ms over five episodes
    (docs/benchmarks.md). Raising the mmap and trim thresholds keeps those pages mapped.
    Returns whether the setting took (False off glibc; then nothing changes).
    """
    import ctypes  # local: only the training loop needs it, and only on Linux
    import ctypes.util
    import sys

    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    ok = mallopt(_M_MMAP_THRESHOLD, 32 * 2**20)  # glibc's largest allowed on 64-bit
    ok &= mallopt(_M_TRIM_THRESHOLD, 2**30)
    ok &= mallopt(_M_TOP_PAD, 64 * 2**20)
    return bool(ok)
