"""The stroke-sequence network: a recogniser that reads the points of a drawing in the order
they were drawn, beside the raster CNN (:mod:`vinci_cli.creativity.recogniser`).

A raster keeps where the ink is and loses how it got there; a sequence keeps the order and
direction of the strokes, which people and the teacher models share (outline first, details
after) and a raster only hints at with its order channel. The two make different mistakes, so
their product of experts (:class:`~vinci_cli.creativity.recogniser.Ensemble`) names people's
drawings better than either (docs/recogniser.md, "The sequence net").

Input (:func:`input_sequence`): the drawing in Quick, Draw!'s simplified style (aligned to the
top-left, longer side 255, RDP ε 2: :func:`~vinci_cli.sketch.strokes.quickdraw_lines`), so a
teacher sample and a person's drawing have the same point density; one row per point,
``(x, y, dx, dy, new stroke, valid)`` with ``x, y`` in ``[-0.5, 0.5]``, ``dx, dy`` four times
the step from the previous point, ``new stroke`` 1 on a stroke's first point, and ``valid`` 1
on every real row (0 on padding); at most ``max_len`` points. Three 1-D convolutions, one
bidirectional LSTM, the mean and the maximum of its outputs over the valid points, dropout
and one linear layer to the logits (the 1-D-convolution-then-LSTM shape of Quick, Draw!'s
published RNN classifier, smaller).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray
from torch import nn
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence

from vinci_cli.errors import InputError
from vinci_cli.sketch.strokes import as_stroke3, quickdraw_lines, stroke3_to_polylines

FEATURES = 6
"""Columns of an input row: x, y, dx, dy, new stroke, valid."""
STEP_SCALE = 4.0
"""``dx, dy`` are this many times the step in ``[-0.5, 0.5]`` units (a typical step of a
simplified drawing, ~10 of 255, becomes ~0.16, near the scale of ``x, y``)."""


def check_layers(channels: Sequence[int], n: int, hidden: int, dropout: float) -> None:
    """The layer fields both recogniser networks share, checked alike (typed errors)."""
    if len(channels) != n or min(channels) < 1:
        raise InputError(f"channels must be {n} positive numbers, got {channels}")
    if hidden < 1:
        raise InputError(f"hidden must be >= 1, got {hidden}")
    if not 0.0 <= dropout < 1.0:
        raise InputError(f"dropout must be in [0, 1), got {dropout}")


def config_from_json(cls: Any, obj: dict[str, Any], what: str) -> Any:
    """A network config dataclass from its ``to_json`` dict; unknown fields refused."""
    unknown = set(obj) - {f.name for f in fields(cls)}
    if unknown:
        raise ValueError(f"unknown {what} fields {sorted(unknown)}")
    kw = dict(obj)
    if "channels" in kw:
        kw["channels"] = tuple(int(c) for c in kw["channels"])
    return cls(**kw)


@dataclass(frozen=True)
class SequenceConfig:
    """The shape of the sequence network and of its input."""

    max_len: int = 160
    """Points kept (the first ones); 99 % of people's simplified drawings have fewer than
    105, the teachers' at τ 1 fewer than 103."""
    channels: tuple[int, int, int] = (48, 64, 96)
    """Output channels of the three 1-D convolutions (kernels 5, 5, 3; ReLU)."""
    hidden: int = 128
    """Units of each direction of the LSTM."""
    dropout: float = 0.2
    """Dropout before the last layer while training (0: none)."""

    def __post_init__(self) -> None:
        if self.max_len < 2:
            raise InputError(f"max_len must be >= 2, got {self.max_len}")
        check_layers(self.channels, 3, self.hidden, self.dropout)

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out["channels"] = list(self.channels)
        return out

    @classmethod
    def from_json(cls, obj: dict[str, Any]) -> SequenceConfig:
        return config_from_json(cls, obj, "sequence network")


def input_sequence(polylines: Sequence[ArrayLike], config: SequenceConfig
                   ) -> NDArray[np.float32]:
    """The ``(k, FEATURES)`` rows of absolute polylines (module docstring); a drawing with
    no points gives one valid row of zeros, so every drawing has a length."""
    lines = [p for p in quickdraw_lines(polylines) if len(p)]
    if not lines:
        row = np.zeros((1, FEATURES), np.float32)
        row[0, 5] = 1.0
        return row
    rows = np.zeros((sum(len(p) for p in lines), FEATURES), np.float32)
    at = 0
    for p in lines:
        rows[at:at + len(p), :2] = np.asarray(p) / 255.0 - 0.5
        rows[at, 4] = 1.0
        at += len(p)
    rows = rows[:config.max_len]
    rows[1:, 2:4] = np.diff(rows[:, :2], axis=0) * STEP_SCALE
    rows[:, 5] = 1.0
    return rows


def collate(rows: Sequence[NDArray[np.float32]]) -> NDArray[np.float32]:
    """``(n, longest, FEATURES)``: the drawings' rows, padded with zeros (``valid`` 0)."""
    out = np.zeros((len(rows), max(len(r) for r in rows), FEATURES), np.float32)
    for i, r in enumerate(rows):
        out[i, :len(r)] = r
    return out


def input_sequences(sketches: Sequence[ArrayLike], config: SequenceConfig
                    ) -> NDArray[np.float32]:
    """The collated input of stroke-3 sketches."""
    rows = []
    for s in sketches:
        s3 = as_stroke3(s)
        rows.append(input_sequence(stroke3_to_polylines(s3) if len(s3) else [], config))
    return collate(rows)


class SequenceNet(nn.Module):
    """Three 1-D convolutions, a bidirectional LSTM, mean and max pooling, ``n_out`` logits."""

    def __init__(self, config: SequenceConfig, n_out: int) -> None:
        super().__init__()
        c1, c2, c3 = config.channels
        self.config = config
        self.conv = nn.ModuleList([nn.Conv1d(FEATURES - 1, c1, 5, padding=2),
                                   nn.Conv1d(c1, c2, 5, padding=2),
                                   nn.Conv1d(c2, c3, 3, padding=1)])
        self.lstm = nn.LSTM(c3, config.hidden, batch_first=True, bidirectional=True)
        self.out = nn.Linear(4 * config.hidden, n_out)

    def forward(self, x: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """Logits of collated rows ``x`` ``(B, T, FEATURES)``; dropout only in training mode
        and only with a ``generator`` (no global random state is used)."""
        valid = x[..., 5]
        lengths = valid.sum(dim=1).long().clamp(min=1)
        h, keep = x[..., :5].transpose(1, 2), valid[:, None, :]
        for conv in self.conv:  # zero the padding after each layer, as a lone drawing's edge
            h = torch.relu(conv(h)) * keep
        h = h.transpose(1, 2)
        packed = pack_padded_sequence(h, lengths.cpu(), batch_first=True, enforce_sorted=False)
        y, _ = pad_packed_sequence(self.lstm(packed)[0], batch_first=True,
                                   total_length=x.shape[1])
        y = y.float()
        mask = valid[..., None].float()
        mean = (y * mask).sum(dim=1) / lengths[:, None].float()
        top = (y - 1e4 * (1.0 - mask)).amax(dim=1)  # padding never wins the max
        h = torch.cat([mean, top], dim=1)
        p = self.config.dropout
        if self.training and p > 0 and generator is not None:
            keep = torch.rand(h.shape, generator=generator, device=h.device) >= p
            h = h * keep / (1 - p)
        return self.out(h)

