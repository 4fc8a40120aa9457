"""Vinci reward plugin: mirror symmetry of the sketch's raster (see README.md)."""

from __future__ import annotations

from typing import Literal, Protocol

import numpy as np
from numpy.typing import NDArray

__version__ = "0.1.0"

Axis = Literal["vertical", "horizontal", "both", "best"]


class _Sketch(Protocol):  # the part of vinci's read-only sketch this plugin uses
    def raster(self, border: int = 0) -> NDArray[np.uint8]: ...


def dilate(mask: NDArray[np.bool_], t: int) -> NDArray[np.bool_]:
    """Binary dilation by a (2t+1)×(2t+1) square (separable: rows, then columns)."""
    if t <= 0:
        return mask
    h, w = mask.shape
    padded = np.pad(mask, t)
    rows = np.zeros((h + 2 * t, w), dtype=bool)
    for k in range(2 * t + 1):
        rows |= padded[:, k : k + w]
    out = np.zeros((h, w), dtype=bool)
    for k in range(2 * t + 1):
        out |= rows[k : k + h, :]
    return out


def mirror_overlap(ink: NDArray[np.bool_], flip_axis: int, tolerance: int = 1) -> float:
    """Dice overlap (with tolerance) of an ink mask and its mirror image, in [0, 1]."""
    total = int(ink.sum())
    if total == 0:
        return 0.0
    mirrored = np.flip(ink, axis=flip_axis)
    matched = np.count_nonzero(ink & dilate(mirrored, tolerance)) + np.count_nonzero(
        mirrored & dilate(ink, tolerance)
    )
    return matched / (2 * total)


class Symmetry:
    """Mirror symmetry of the sketch's ink: 2·overlap − 1 (Dice of ink vs its mirror)."""

    def __init__(self, axis: Axis = "best", tolerance: int = 1) -> None:
        """``axis``: the mirror line, vertical, horizontal, both (their mean) or best (the
        better of the two); ``tolerance``: pixels an ink pixel may miss its mirror image by."""
        if axis not in ("vertical", "horizontal", "both", "best"):
            raise ValueError(f"axis must be vertical, horizontal, both or best, not {axis!r}")
        if tolerance < 0:
            raise ValueError(f"tolerance must be >= 0, got {tolerance}")
        self.axis = axis
        self.tolerance = tolerance
        self.last_components: dict[str, float] = {}

    def __call__(self, sketch: _Sketch) -> float:
        ink = sketch.raster(0) == 0
        if not ink.any():
            self.last_components = {}
            return -1.0
        # image axis 1 is x: flipping it mirrors left-right about a vertical line
        lr = mirror_overlap(ink, 1, self.tolerance)
        ud = mirror_overlap(ink, 0, self.tolerance)
        self.last_components = {"vertical": 2 * lr - 1, "horizontal": 2 * ud - 1}
        score = {
            "vertical": lr,
            "horizontal": ud,
            "both": (lr + ud) / 2,
            "best": max(lr, ud),
        }[self.axis]
        return 2.0 * score - 1.0
