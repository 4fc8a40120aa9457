"""The arithmetic of a training step: ``fp32``, or ``bf16`` mixed precision.

``bf16`` runs the matmuls, convolutions and the fused LSTM under ``torch.autocast`` in
bfloat16 while the weights, the optimiser and the losses stay fp32 (mixed precision,
Micikevicius et al. 2018; bfloat16 keeps fp32's exponent range, so it needs no loss
scaling). On CPUs with AVX512-BF16 or AMX a bf16 matmul is several times faster than an
fp32 one (docs/benchmarks.md). No torch at import: the torch-free training configs,
which the CLI's help reads, check their field with it.
"""

from __future__ import annotations

from contextlib import AbstractContextManager
from typing import Any

from vinci_cli.errors import InputError

PRECISIONS = ("fp32", "bf16")
"""The arithmetic a training step may run in."""


def check_precision(value: str, option: str = "--precision") -> str:
    """``value`` if it names a precision, else an InputError naming ``option``."""
    if value not in PRECISIONS:
        raise InputError(f"{option} must be one of {', '.join(PRECISIONS)}, got {value!r}")
    return value


def autocast(device: Any, precision: str) -> AbstractContextManager[Any]:
    """The context a training step's forward pass and loss run in on ``device``."""
    import torch

    return torch.autocast(torch.device(device).type, dtype=torch.bfloat16,
                          enabled=precision == "bf16")
