"""Each class's own correction to the mixture-density output layer.

Ha & Eck's models know one class and have one MDN head, ``y = W h + b`` (eq. 3–4 read
their mixture off ``y``). A class-conditional model shares that head among its classes;
here each class ``c`` adds its own low-rank correction,

    y = W h + b + B_c (A_c h) + d_c,      A_c ∈ R^{r×H}, B_c ∈ R^{O×r},

started at zero (``B_c = d_c = 0``), so a model trained further with heads begins as the
model without them. With the class fixed it is one matrix, ``W + B_c A_c``, which
:func:`vinci_cli.model.classes.bind_class` folds into an ordinary one-class model.
Measured on the drawer (docs/pretrain.md, "Per-class output heads"): rank 64 did not make
its drawings more recognisable; a full matrix a class did, by 3 points, over the size budget.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn


class ClassHead(nn.Module):
    """Per-class low-rank corrections ``B_c A_c`` and biases ``d_c`` of an MDN head."""

    def __init__(self, n_classes: int, hidden: int, out: int, rank: int) -> None:
        super().__init__()
        self.a = nn.Parameter(torch.empty(n_classes, hidden, rank))
        self.b = nn.Parameter(torch.zeros(n_classes, rank, out))
        self.bias = nn.Parameter(torch.zeros(n_classes, out))

    @torch.no_grad()
    def reset_parameters(self, generator: torch.Generator) -> None:
        """A_c uniform in ±1/√H (a linear layer's default), B_c and d_c zero: the
        correction starts at nothing and A still gets a gradient through B (as LoRA
        starts its adapters)."""
        bound = 1.0 / math.sqrt(self.a.shape[1])
        nn.init.uniform_(self.a, -bound, bound, generator=generator)
        self.b.zero_()
        self.bias.zero_()

    def forward(self, h: Tensor, labels: Tensor) -> Tensor:
        """The correction for ``h (B, H)`` or ``(B, T, H)``, sketch ``b`` of class
        ``labels[b]``."""
        a, b, d = self.a[labels], self.b[labels], self.bias[labels]
        if h.dim() == 2:
            return torch.bmm(torch.bmm(h.unsqueeze(1), a), b).squeeze(1) + d
        return torch.bmm(torch.bmm(h, a), b) + d.unsqueeze(1)

    @torch.no_grad()
    def folded(self, index: int | None) -> tuple[Tensor, Tensor]:
        """``(ΔW (O, H), Δb (O,))`` to add to the shared head: class ``index``'s correction,
        or with None the mean of the classes' (the mean-class model)."""
        if index is not None:
            return (self.a[index] @ self.b[index]).T, self.bias[index]
        return torch.bmm(self.a, self.b).mean(dim=0).T, self.bias.mean(dim=0)
