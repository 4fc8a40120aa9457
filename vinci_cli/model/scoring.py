"""The ``vinci score`` likelihood: per-step NLL of pixel sketches under Sketch-RNN decoders.

For a stroke-3 pixel sketch of n rows, each of the n + 1 targets (the rows, then the end
token) adds its pen NLL and each of the n offsets its mixture NLL as a density over pixels
(Ha & Eck 2017, eqs. 9–10 with the Jacobian 2·ln s of pixels → model units); the score is
the total / (n + 1). :class:`ScoringBank` stacks decoders of one shape into batched
matmuls; :class:`IncrementalScorer` scores a growing sketch one row at a time.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor

from vinci_cli.model.lstm import LNParams, lstm_update
from vinci_cli.model.mixture import offset_log_density
from vinci_cli.model.sketch_rnn import SketchRNN
from vinci_cli.sketch.strokes import as_stroke3, check_finite


class _Group(NamedTuple):
    """Models of one shape stacked for batched matmuls (index = position in the bank).
    ``w`` and ``w_out`` have one slice shared by all G models when their matrices are equal
    (the classes of one class-conditional model differ only in biases and start state)."""

    index: list[int]
    w: Tensor  # (G or 1, 5 + H, 4H): pen-5 input rows then recurrent rows
    b: Tensor  # (G, 1, 4H)
    w_out: Tensor  # (G or 1, H, 3 + 6M)
    b_out: Tensor  # (G, 1, 3 + 6M)
    h0: Tensor  # (G, 1, H)
    c0: Tensor  # (G, 1, H)
    ln: LNParams | None
    scale: Tensor  # (G, 1)
    forget_bias: float
    num_mixture: int


def _group_key(model: SketchRNN) -> tuple:
    c = model.config
    return (c.dec_rnn_size, c.num_mixture, c.layer_norm, c.forget_bias, str(model.device))


def _affine(b: Tensor, x: Tensor, w: Tensor) -> Tensor:
    """``b + x @ w`` for ``x`` (G, B, in): one GEMM over all G·B rows when ``w`` is shared
    (its weights read once a step, not G times: the 24 classes of the 512-unit default
    score one drawing 3-4x faster this way, docs/benchmarks.md), else G batched ones."""
    if w.shape[0] == 1 and x.shape[0] > 1:
        return torch.matmul(x, w[0]) + b
    return torch.baddbmm(b, x, w)


def _shared_matrices(models: list[SketchRNN]) -> bool:
    """True when every model has the first one's decoder matrices (pen input rows,
    recurrent and output weights): they can be stored once."""
    first = models[0].decoder
    return all(
        torch.equal(m.decoder.cell.weight_ih[:5], first.cell.weight_ih[:5])
        and torch.equal(m.decoder.cell.weight_hh, first.cell.weight_hh)
        and torch.equal(m.decoder.output.weight, first.output.weight)
        for m in models[1:]
    )


def _build_group(models: list[SketchRNN], index: list[int], dtype: torch.dtype,
                 shared: bool = False) -> _Group:
    ws, bs, wos, bos, h0s, c0s, lns = [], [], [], [], [], [], []
    for m in models:
        if m.decoder.class_head is not None:
            raise ValueError("a model with class heads is scored one class at a time "
                             "(bind_class)")
        cell = m.decoder.cell
        hidden = cell.hidden_size
        ws.append(torch.cat([cell.weight_ih[:5], cell.weight_hh], dim=0))
        bs.append(cell.bias if cell.bias is not None else torch.zeros(4 * hidden, device=m.device))
        wos.append(m.decoder.output.weight.t())
        bos.append(m.decoder.output.bias)
        # Conditional models are scored at the prior mean z = 0: h0, c0 = tanh(b_init).
        if m.decoder.init is not None:
            hc = torch.tanh(m.decoder.init.bias)
            h0s.append(hc[:hidden])
            c0s.append(hc[hidden:])
        else:
            h0s.append(torch.zeros(hidden, device=m.device))
            c0s.append(torch.zeros(hidden, device=m.device))
        lns.append(cell.ln_params())
    ln = None
    if lns[0] is not None:
        ln = LNParams(*(torch.stack([p[i] for p in lns])[:, None] for i in range(4)))
    cfg = models[0].config

    def cast(t: Tensor) -> Tensor:
        return t.detach().to(dtype)

    keep = 1 if shared else len(models)
    return _Group(
        index=index,
        w=cast(torch.stack(ws[:keep])),
        b=cast(torch.stack(bs)[:, None]),
        w_out=cast(torch.stack(wos[:keep])),
        b_out=cast(torch.stack(bos)[:, None]),
        h0=cast(torch.stack(h0s)[:, None]),
        c0=cast(torch.stack(c0s)[:, None]),
        ln=None if ln is None else LNParams(*(cast(t) for t in ln)),
        scale=torch.tensor(
            [m.config.scale_factor for m in models], device=models[0].device, dtype=dtype
        )[:, None],
        forget_bias=cfg.forget_bias,
        num_mixture=cfg.num_mixture,
    )


def _step_nll(y: Tensor, dx: Tensor, dy: Tensor, pen: Tensor, m: int) -> tuple[Tensor, Tensor]:
    """Per-item offset NLL (normalised units) and pen NLL (temperature 1) of ``(G, B)``."""
    offset = -offset_log_density(y, dx, dy, m)
    log_pen = torch.log_softmax(y[..., :3], dim=-1)
    pen_nll = -log_pen.gather(-1, pen.expand(y.shape[0], -1)[..., None])[..., 0]
    return offset, pen_nll


class ScoringBank:
    """Many decoders scored together: models of the same shape are stacked and run as one.

    Build it once for repeated scoring (the classifier's model bank); :func:`sketch_nll`
    builds one per call. Conditional models are scored as decoders at the prior mean z = 0.
    ``dtype`` float64 (default) keeps the score exact to ~1e-9; float32 is 1.6–2.3× faster
    and agrees to ~3e-5 relative (LSTM round-off over long sketches). Models whose decoder
    matrices are equal (the classes of one class-conditional model, :func:`all_classes`)
    share one copy and run as one GEMM a step (``share_matrices=False``: stacked like any
    others, for comparison).
    """

    def __init__(
        self,
        models: Any,
        batch_size: int = 64,
        dtype: torch.dtype = torch.float64,
        max_stack: int = 4,
        share_matrices: bool = True,
    ) -> None:
        # The models are not kept: the groups hold what scoring needs (one copy of shared
        # matrices), so the bound class models of ``all_classes`` can be freed.
        models = [models] if isinstance(models, SketchRNN) else list(models)
        if not models:
            raise ValueError("sketch_nll needs at least one model")
        self.n_models = len(models)
        if any(m.config.classes for m in models):
            raise ValueError("a class-conditional model is scored one class at a time: "
                             "give MODEL:CLASS (e.g. default:sheep)")
        self.batch_size = int(batch_size)
        groups: dict[tuple, list[int]] = {}
        for i, m in enumerate(models):
            groups.setdefault(_group_key(m), []).append(i)
        with torch.no_grad():
            self.groups = []
            for idx in groups.values():
                members = [models[i] for i in idx]
                if share_matrices and len(idx) > 1 and _shared_matrices(members):
                    # one matrix for all: a single GEMM a step, however many models
                    self.groups.append(_build_group(members, idx, dtype, shared=True))
                    continue
                # Stacks of a few models: their weights stay in cache over the time loop,
                # which measured faster than one stack of all (docs/benchmarks.md).
                for k in range(0, len(idx), max_stack):
                    chunk = idx[k : k + max_stack]
                    self.groups.append(
                        _build_group([models[i] for i in chunk], chunk, dtype))

    def __len__(self) -> int:
        return self.n_models

    @torch.no_grad()
    def nll(self, sketches: Any) -> np.ndarray:
        """Per-step NLL ``(n_models, n_sketches)`` of stroke-3 pixel sketches (float64)."""
        # SketchRecord-like objects are scored by their ``strokes``.
        sk = [check_finite(as_stroke3(getattr(s, "strokes", s))) for s in _sketch_list(sketches)]
        out = np.zeros((self.n_models, len(sk)), dtype=np.float64)
        if not sk:
            return out
        order = np.argsort([len(s) for s in sk], kind="stable")
        for start in range(0, len(sk), self.batch_size):
            chunk = order[start : start + self.batch_size]
            batch = [sk[i] for i in chunk]
            for g in self.groups:
                out[np.ix_(g.index, chunk)] = self._score_group(g, batch)
        return out

    def _score_group(self, g: _Group, sketches: list[np.ndarray]) -> np.ndarray:
        device = g.w.device
        lengths = np.array([len(s) for s in sketches])
        steps = int(lengths.max()) + 1
        batch = len(sketches)
        # targets in pixels (B, T, 3) and pen class (B, T): rows, then the end token.
        xy = np.zeros((batch, steps, 2), dtype=np.float32)
        pen = np.full((batch, steps), 2, dtype=np.int64)
        for b, s in enumerate(sketches):
            xy[b, : len(s)] = s[:, 0:2]
            pen[b, : len(s)] = (s[:, 2] > 0.5).astype(np.int64)
        xy_t = torch.from_numpy(xy).to(device, g.w.dtype)
        pen_t = torch.from_numpy(pen).to(device)
        len_t = torch.from_numpy(lengths).to(device)
        groups = len(g.index)
        hidden = g.h0.shape[-1]
        h = g.h0.expand(groups, batch, hidden).contiguous()
        c = g.c0.expand(groups, batch, hidden).contiguous()
        x = torch.zeros(groups, batch, 5, device=device, dtype=g.w.dtype)
        x[..., 2] = 1.0
        total = torch.zeros(groups, batch, dtype=torch.float64, device=device)
        for t in range(steps):
            gates = _affine(g.b, torch.cat([x, h], dim=-1), g.w)
            h, c = lstm_update(gates, c, g.forget_bias, g.ln)
            y = _affine(g.b_out, h, g.w_out)
            dx = xy_t[None, :, t, 0] / g.scale
            dy = xy_t[None, :, t, 1] / g.scale
            off, pen_nll = _step_nll(y, dx, dy, pen_t[None, :, t], g.num_mixture)
            live_off = (t < len_t)[None]
            live_pen = (t <= len_t)[None]
            total += (
                torch.where(live_off, off, 0).double() + torch.where(live_pen, pen_nll, 0).double()
            )
            if t + 1 < steps:
                x = torch.zeros(groups, batch, 5, device=device, dtype=g.w.dtype)
                x[..., 0] = dx
                x[..., 1] = dy
                x[..., 2:5] = torch.nn.functional.one_hot(pen_t[:, t], 3).to(x.dtype)[None]
        # pixel-space density: each offset target adds 2·ln s (Jacobian of pixels → units)
        log_s = torch.log(g.scale.double())
        total += 2.0 * log_s * len_t[None].double()
        return (total / (len_t[None].double() + 1)).cpu().numpy()


def _sketch_list(sketches: Any) -> list:
    if isinstance(sketches, np.ndarray) and sketches.dtype != object and sketches.ndim == 2:
        return [sketches]
    if hasattr(sketches, "strokes"):
        return [sketches]
    return list(sketches)


def sketch_nll(models: Any, sketches: Any) -> np.ndarray:
    """The ``vinci score`` likelihood: per-step NLL ``(n_models, n_sketches)`` (float64).

    For a stroke-3 pixel sketch of n rows and a model with scale factor s: targets are the
    n rows as stroke-5 ``(dx/s, dy/s, 1-lift, lift, 0)`` then the end token; inputs are the
    start token then rows 0..n-1. Each target adds its pen NLL (softmax, temperature 1);
    each of the n non-end targets adds the mixture NLL of its offset as a density over
    pixels (normalised NLL + 2·ln s). nll = total / (n + 1). Accepts one model or many,
    one sketch or many; models of equal shape are scored in one stacked pass.
    """
    return ScoringBank(models).nll(sketches)


class IncrementalScorer:
    """Scores a sketch one stroke-3 row at a time under many models (per-env-step costs).

    Keeps each model's decoder state for ``batch`` parallel sketches. ``score(rows)`` returns
    the NLL ``(n_models, batch)`` of the next rows given all rows so far (pixel-space, the
    :func:`sketch_nll` terms) and advances; ``end_nll()`` is the pen NLL of ending now.
    Summing ``score`` over a sketch's rows plus ``end_nll()`` gives ``sketch_nll · (n+1)``.
    """

    def __init__(self, models: Any, batch: int = 1, dtype: torch.dtype = torch.float32) -> None:
        # float32 by default: per-step rewards need speed more than the last 1e-5.
        self.bank = models if isinstance(models, ScoringBank) else ScoringBank(models, dtype=dtype)
        self.batch = int(batch)
        if self.batch < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        self.reset()

    @torch.no_grad()
    def reset(self, index: Any = None) -> None:
        """Start new sketches: all of them, or the batch items in ``index``."""
        if index is None:
            self._h = [g.h0.expand(len(g.index), self.batch, -1).clone() for g in self.bank.groups]
            self._c = [g.c0.expand(len(g.index), self.batch, -1).clone() for g in self.bank.groups]
            self._y = [None] * len(self.bank.groups)
            self._x = []
            for k, g in enumerate(self.bank.groups):
                x = torch.zeros(len(g.index), self.batch, 5, device=g.w.device, dtype=g.w.dtype)
                x[..., 2] = 1.0
                self._x.append(x)
                self._advance(k)
            return
        idx = torch.as_tensor(np.atleast_1d(index), dtype=torch.long)
        for k, g in enumerate(self.bank.groups):
            self._h[k][:, idx] = g.h0
            self._c[k][:, idx] = g.c0
            self._x[k][:, idx] = torch.tensor(
                [0.0, 0.0, 1.0, 0.0, 0.0], device=g.w.device, dtype=g.w.dtype
            )
            h, c = self._h[k][:, idx], self._c[k][:, idx]
            gates = _affine(g.b, torch.cat([self._x[k][:, idx], h], dim=-1), g.w)
            h, c = lstm_update(gates, c, g.forget_bias, g.ln)
            self._h[k][:, idx], self._c[k][:, idx] = h, c
            self._y[k][:, idx] = _affine(g.b_out, h, g.w_out)

    def _advance(self, k: int) -> None:
        g = self.bank.groups[k]
        gates = _affine(g.b, torch.cat([self._x[k], self._h[k]], dim=-1), g.w)
        self._h[k], self._c[k] = lstm_update(gates, self._c[k], g.forget_bias, g.ln)
        self._y[k] = _affine(g.b_out, self._h[k], g.w_out)

    @torch.no_grad()
    def score(self, rows: Any) -> np.ndarray:
        """NLL of the next stroke-3 pixel rows ``(batch, 3)`` (or ``(3,)``), then advance."""
        r = np.asarray(rows, dtype=np.float32).reshape(-1, 3)
        if len(r) != self.batch:
            raise ValueError(f"expected {self.batch} rows, got {len(r)}")
        check_finite(r)
        out = np.zeros((len(self.bank), self.batch), dtype=np.float64)
        for k, g in enumerate(self.bank.groups):
            device = g.w.device
            xy = torch.from_numpy(r[:, 0:2]).to(device, g.w.dtype)
            pen = torch.from_numpy((r[:, 2] > 0.5).astype(np.int64)).to(device)
            dx, dy = xy[None, :, 0] / g.scale, xy[None, :, 1] / g.scale
            off, pen_nll = _step_nll(self._y[k], dx, dy, pen[None], g.num_mixture)
            nll = off.double() + pen_nll.double() + 2.0 * torch.log(g.scale.double())
            out[g.index] = nll.cpu().numpy()
            x = torch.zeros_like(self._x[k])
            x[..., 0], x[..., 1] = dx, dy
            x[..., 2:5] = torch.nn.functional.one_hot(pen, 3).to(x.dtype)[None]
            self._x[k] = x
            self._advance(k)
        return out

    @torch.no_grad()
    def end_nll(self) -> np.ndarray:
        """Pen NLL ``(n_models, batch)`` of the end token at the current position."""
        out = np.zeros((len(self.bank), self.batch), dtype=np.float64)
        for k, g in enumerate(self.bank.groups):
            log_pen = torch.log_softmax(self._y[k][..., :3], dim=-1)
            out[g.index] = (-log_pen[..., 2]).double().cpu().numpy()
        return out
