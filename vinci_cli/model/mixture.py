"""The mixture density network (MDN) head of Sketch-RNN (Ha & Eck 2017, eqs. 3–6 and 9).

The decoder's output layer gives, per step, 3 pen logits and ``num_mixture`` bivariate
normals over the next offset ``(Δx, Δy)``: weights π, means μx, μy, log σx, log σy and a
raw correlation (ρ = tanh). Training (:meth:`SketchRNN.losses`), sampling and scoring all
read it through :func:`split_output` and :func:`offset_log_density`, so the density is
written once. Units: normalised model units (pixels / ``scale_factor``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor


class MixtureParams(NamedTuple):
    """One decoder step's output distribution (eqs. 3–6); all shapes (B, M) except pen."""

    pen_logits: Tensor
    """(B, 3) logits of (p1, p2, p3)."""
    pi_logits: Tensor
    mu_x: Tensor
    mu_y: Tensor
    log_sigma_x: Tensor
    log_sigma_y: Tensor
    rho: Tensor
    """Correlation, already tanh'd into (-1, 1)."""



def split_output(y: Tensor, num_mixture: int) -> MixtureParams:
    """Split raw MDN outputs ``(…, 3 + 6M)``: 3 pen logits, then M each of π, μx, μy,
    log σx, log σy, raw ρ (the sketch-rnn and sketch-rnn-js layout)."""
    m = num_mixture
    pen = y[..., :3]
    pi, mx, my, lsx, lsy, r = y[..., 3 : 3 + 6 * m].split(m, dim=-1)
    return MixtureParams(pen, pi, mx, my, lsx, lsy, torch.tanh(r))



def guide_logits(y: Tensor, y_free: Tensor, num_mixture: int, weight: float | Tensor
                 ) -> Tensor:
    """Class guidance on the discrete choices of one step: the pen and π logits become
    ``u + (1 + w)(c − u)`` — the categorical ``p_c^{1+w} / p_u^w``, renormalised, as
    classifier-free guidance forms it (Ho & Salimans 2022, eq. 6) — where ``c`` are the
    class-conditional outputs ``y`` and ``u`` those of a model given no class
    (``y_free``). The offsets' μ, σ, ρ stay the conditional ones: guidance picks which
    component and which pen state, not where a component puts the pen. ``weight`` is a
    number or a ``(batch, 1)`` tensor (one w a row); a number 0 returns ``y``."""
    if not isinstance(weight, Tensor) and weight == 0.0:
        return y
    k = 3 + num_mixture  # 3 pen logits, then the M mixture weights
    guided = y_free[..., :k] + (1.0 + weight) * (y[..., :k] - y_free[..., :k])
    return torch.cat([guided, y[..., k:]], dim=-1)


def temper(y: Tensor, num_mixture: int, temperature: float) -> Tensor:
    """Raw outputs whose distribution is the one sampled at ``temperature`` τ (sketch-rnn-js,
    Ha & Eck sect. 3.3): π and pen logits divided by 0.5 + 0.5τ, σx and σy scaled by √τ,
    μ and ρ unchanged. So :func:`offset_log_density` and the pen's log-softmax of the
    result are the exact log-density of what the sampler draws at τ; τ = 1 returns ``y``."""
    if temperature == 1.0:
        return y
    m = num_mixture
    soft = 0.5 + 0.5 * temperature
    half_log = 0.5 * math.log(temperature)
    pen, pi, mx, my, lsx, lsy, r = y[..., :3], *y[..., 3 : 3 + 6 * m].split(m, dim=-1)
    return torch.cat([pen / soft, pi / soft, mx, my, lsx + half_log, lsy + half_log, r,
                      y[..., 3 + 6 * m:]], dim=-1)


def _log_one_minus_tanh2(r: Tensor) -> Tensor:
    """log(1 − tanh(r)²) = −2·log cosh(r), stable for large |r|."""
    a = r.abs()
    return -2.0 * (a + torch.log1p(torch.exp(-2.0 * a)) - math.log(2.0))


def _correlated_quadratic(zx: Tensor, zy: Tensor, r: Tensor) -> Tensor:
    """(zx² + zy² − 2ρ·zx·zy) / (1 − ρ²) with ρ = tanh(r), without cancellation.

    Trained models put ρ within 1e-13 of ±1, where ``1 − ρ`` computed from ρ loses every
    digit; ``1 − |ρ| = 2e/(1 + e)``, ``e = exp(−2|r|)``, keeps them, and
    ``zx² + zy² − 2ρ·zx·zy = (zx − s·zy)² + 2s(1 − |ρ|)·zx·zy`` with ``s = sign ρ``.
    """
    e = torch.exp(-2.0 * r.abs())
    one_m_a = 2.0 * e / (1.0 + e)
    one_p_a = 2.0 / (1.0 + e)
    s = torch.where(r >= 0, 1.0, -1.0).to(zx.dtype)
    d = zx - s * zy
    return (d * d + 2.0 * s * one_m_a * zx * zy) / (one_m_a * one_p_a)


def offset_log_density(y: Tensor, dx: Tensor, dy: Tensor, num_mixture: int) -> Tensor:
    """log Σ_j π_j N(dx, dy | μ_j, σ_j, ρ_j) from raw outputs ``y (…, 3 + 6M)`` (eq. 9).

    In normalised units; computed with log-sum-exp (no epsilon) so it is exact.
    """
    m = num_mixture
    pi, mx, my, lsx, lsy, r = y[..., 3 : 3 + 6 * m].split(m, dim=-1)
    log_pi = torch.log_softmax(pi, dim=-1)
    zx = (dx[..., None] - mx) * torch.exp(-lsx)
    zy = (dy[..., None] - my) * torch.exp(-lsy)
    q = _correlated_quadratic(zx, zy, r)
    log_n = -math.log(2.0 * math.pi) - lsx - lsy - 0.5 * _log_one_minus_tanh2(r) - 0.5 * q
    return torch.logsumexp(log_pi + log_n, dim=-1)


