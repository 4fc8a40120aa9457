"""Stroke formats and the pure functions that convert and measure them.

Formats
-------
**stroke-3** ``(dx, dy, lift)``, shape ``(N, 3)``: the format of Quick, Draw! and the
sketch-rnn ``.npz`` files. Row ``i`` moves the pen by ``(dx, dy)`` from the previous point
(the first row from the origin ``(0, 0)``); ``lift = 1`` means the pen leaves the paper
*after* reaching this point, so the next row is a move, not a line. The pen starts up: the
first row is always a move. A canonical sketch ends with ``lift = 1``.

**stroke-5** ``(dx, dy, p1, p2, p3)``, shape ``(N, 5)``: Ha & Eck (2017), section 3.1. The
pen state is one-hot: ``p1`` the pen stays down and draws the next line, ``p2`` the pen is
lifted after this point, ``p3`` the sketch has ended (an end row carries no offset). Row
``(dx, dy, l)`` of stroke-3 is ``(dx, dy, 1 - l, l, 0)`` of stroke-5.

**polylines**: a list of ``(k, 2)`` arrays of absolute points, one per pen-down run.

Every function here is pure: inputs are never mutated and a new array is returned.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float32]

END_TOKEN = np.array([0.0, 0.0, 0.0, 0.0, 1.0], dtype=np.float32)
START_TOKEN = np.array([0.0, 0.0, 1.0, 0.0, 0.0], dtype=np.float32)


class BBox(NamedTuple):
    """Axis-aligned bounding box of a sketch's absolute points."""

    min_x: float
    min_y: float
    max_x: float
    max_y: float

    @property
    def width(self) -> float:
        return self.max_x - self.min_x

    @property
    def height(self) -> float:
        return self.max_y - self.min_y


def as_stroke3(strokes: ArrayLike) -> FloatArray:
    """Return ``strokes`` as a new float32 ``(N, 3)`` array; raise ValueError if not stroke-3."""
    arr = np.array(strokes, dtype=np.float32, copy=True)
    if arr.size == 0:
        return np.zeros((0, 3), dtype=np.float32)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"stroke-3 needs shape (N, 3), got {arr.shape}")
    return arr


def as_stroke5(strokes: ArrayLike) -> FloatArray:
    """Return ``strokes`` as a new float32 ``(N, 5)`` array; raise ValueError if not stroke-5."""
    arr = np.array(strokes, dtype=np.float32, copy=True)
    if arr.size == 0:
        return np.zeros((0, 5), dtype=np.float32)
    if arr.ndim != 2 or arr.shape[1] != 5:
        raise ValueError(f"stroke-5 needs shape (N, 5), got {arr.shape}")
    return arr


def stroke3_to_stroke5(strokes: ArrayLike, end: bool = True) -> FloatArray:
    """Convert stroke-3 to stroke-5, appending the end token ``(0, 0, 0, 0, 1)`` if ``end``."""
    s3 = as_stroke3(strokes)
    lift = (s3[:, 2] > 0.5).astype(np.float32)
    s5 = np.zeros((len(s3) + int(end), 5), dtype=np.float32)
    s5[: len(s3), 0:2] = s3[:, 0:2]
    s5[: len(s3), 2] = 1.0 - lift
    s5[: len(s3), 3] = lift
    if end:
        s5[-1] = END_TOKEN
    return s5


def stroke5_to_stroke3(strokes: ArrayLike) -> FloatArray:
    """Convert stroke-5 to stroke-3, stopping at the first end row (``p3`` the largest pen).

    The pen state of each row is the argmax of ``(p1, p2, p3)``, so sampled or soft pen
    values are accepted as well as one-hot ones.
    """
    s5 = as_stroke5(strokes)
    if len(s5) == 0:
        return np.zeros((0, 3), dtype=np.float32)
    pen = np.argmax(s5[:, 2:5], axis=1)
    ends = np.flatnonzero(pen == 2)
    n = int(ends[0]) if len(ends) else len(s5)
    s3 = np.zeros((n, 3), dtype=np.float32)
    s3[:, 0:2] = s5[:n, 0:2]
    s3[:, 2] = (pen[:n] == 1).astype(np.float32)
    return s3


def to_absolute(strokes: ArrayLike, origin: tuple[float, float] = (0.0, 0.0)) -> FloatArray:
    """Absolute ``(N, 2)`` points of a stroke-3 sketch starting at ``origin``."""
    s3 = as_stroke3(strokes)
    return (np.cumsum(s3[:, 0:2], axis=0, dtype=np.float64) + np.asarray(origin)).astype(
        np.float32
    )


def stroke3_to_polylines(
    strokes: ArrayLike, origin: tuple[float, float] = (0.0, 0.0)
) -> list[FloatArray]:
    """Split a stroke-3 sketch into absolute polylines, one per pen-down run.

    A trailing run without a final ``lift`` is kept as a polyline too.
    """
    s3 = as_stroke3(strokes)
    points = to_absolute(s3, origin)
    cuts = np.flatnonzero(s3[:, 2] > 0.5) + 1
    return [p for p in np.split(points, cuts) if len(p)]


def polylines_to_stroke3(
    polylines: Sequence[ArrayLike], origin: tuple[float, float] = (0.0, 0.0)
) -> FloatArray:
    """Join absolute polylines into a canonical stroke-3 sketch (each run ends with lift 1)."""
    runs = [np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in polylines]
    runs = [r for r in runs if len(r)]
    if not runs:
        return np.zeros((0, 3), dtype=np.float32)
    points = np.concatenate(runs, axis=0)
    deltas = np.diff(points, axis=0, prepend=np.asarray(origin, dtype=np.float64)[None, :])
    lift = np.zeros(len(points), dtype=np.float64)
    lift[np.cumsum([len(r) for r in runs]) - 1] = 1.0
    return np.column_stack([deltas, lift]).astype(np.float32)


def bbox(strokes: ArrayLike, origin: tuple[float, float] = (0.0, 0.0)) -> BBox:
    """Bounding box of the absolute points of a stroke-3 sketch (origin-only if empty)."""
    points = to_absolute(strokes, origin)
    if len(points) == 0:
        return BBox(origin[0], origin[1], origin[0], origin[1])
    return points_bbox(points)


def points_bbox(points: ArrayLike) -> BBox:
    """Bounding box of a non-empty ``(n, 2)`` array of absolute points."""
    pts = np.asarray(points)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return BBox(float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


def ink_length(strokes: ArrayLike) -> float:
    """Total length of the pen-down lines (moves with the pen up do not count)."""
    s3 = as_stroke3(strokes)
    if len(s3) < 2:
        return 0.0
    # Row i draws a line iff the previous row left the pen down.
    drawn = s3[:-1, 2] <= 0.5
    seg = np.hypot(s3[1:, 0], s3[1:, 1])
    return float(seg[drawn].sum())


def dataset_scale_factor(sketches: Sequence[ArrayLike]) -> float:
    """The sketch-rnn normalising factor: std of all ``dx`` and ``dy`` values of a data set."""
    offsets = [as_stroke3(s)[:, 0:2].ravel() for s in sketches if len(s)]
    if not offsets:
        raise ValueError("cannot compute a scale factor of an empty data set")
    std = float(np.std(np.concatenate(offsets).astype(np.float64)))
    if not np.isfinite(std) or std <= 0:
        raise ValueError("the data set's offsets have zero or non-finite spread")
    return std


def normalise(strokes: ArrayLike, scale_factor: float) -> FloatArray:
    """Divide the offsets by ``scale_factor`` (pixels → model units); pen columns untouched."""
    if not scale_factor > 0:
        raise ValueError(f"scale_factor must be positive, got {scale_factor}")
    out = np.array(strokes, dtype=np.float32, copy=True)
    out[:, 0:2] /= np.float32(scale_factor)
    return out


def denormalise(strokes: ArrayLike, scale_factor: float) -> FloatArray:
    """Multiply the offsets by ``scale_factor`` (model units → pixels)."""
    if not scale_factor > 0:
        raise ValueError(f"scale_factor must be positive, got {scale_factor}")
    out = np.array(strokes, dtype=np.float32, copy=True)
    out[:, 0:2] *= np.float32(scale_factor)
    return out


def clip_offsets(strokes: ArrayLike, max_offset: float) -> FloatArray:
    """Clip ``dx`` and ``dy`` to ``[-max_offset, max_offset]`` (stroke-3 or stroke-5)."""
    if not max_offset > 0:
        raise ValueError(f"max_offset must be positive, got {max_offset}")
    out = np.array(strokes, dtype=np.float32, copy=True)
    out[:, 0:2] = np.clip(out[:, 0:2], -max_offset, max_offset)
    return out


def rdp(points: ArrayLike, epsilon: float) -> FloatArray:
    """Ramer–Douglas–Peucker simplification of one absolute polyline ``(k, 2)``.

    Keeps the end points and every point farther than ``epsilon`` from the chord. Distances
    are to the chord *segment*, not its infinite line, so a stroke that overshoots and comes
    back keeps its turning point: every dropped point lies within ``epsilon`` of the result.
    """
    if epsilon < 0:
        raise ValueError(f"epsilon must be >= 0, got {epsilon}")
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(pts) < 3:
        return pts.astype(np.float32)
    # plain Python floats: ~5x faster than numpy calls on the short runs of a drawing; the
    # distance is to the chord segment (t clipped to [0, 1]); the first farthest point wins
    xs, ys = pts[:, 0].tolist(), pts[:, 1].tolist()
    keep = [False] * len(xs)
    keep[0] = keep[-1] = True
    stack = [(0, len(xs) - 1)]
    while stack:
        lo, hi = stack.pop()
        if hi - lo < 2:
            continue
        ax, ay = xs[lo], ys[lo]
        abx, aby = xs[hi] - ax, ys[hi] - ay
        denom = abx * abx + aby * aby
        best, at = -1.0, lo + 1
        for j in range(lo + 1, hi):
            if denom == 0:
                d = math.hypot(xs[j] - ax, ys[j] - ay)
            else:
                t = min(1.0, max(0.0, ((xs[j] - ax) * abx + (ys[j] - ay) * aby) / denom))
                d = math.hypot(xs[j] - (ax + t * abx), ys[j] - (ay + t * aby))
            if d > best:
                best, at = d, j
        if best > epsilon:
            keep[at] = True
            stack.extend([(lo, at), (at, hi)])
    return pts[np.array(keep)].astype(np.float32)


def smooth_polyline(points: ArrayLike, passes: int = 1) -> FloatArray:
    """One absolute polyline ``(k, 2)`` filtered ``passes`` times by the binomial kernel
    ``(1, 2, 1) / 4`` over its interior points; the end points stay where they are (pure)."""
    if passes < 0:
        raise ValueError(f"passes must be >= 0, got {passes}")
    pts = np.array(points, dtype=np.float64).reshape(-1, 2)
    for _ in range(passes if len(pts) >= 3 else 0):
        pts[1:-1] = 0.25 * pts[:-2] + 0.5 * pts[1:-1] + 0.25 * pts[2:]
    return pts.astype(np.float32)


def simplify(strokes: ArrayLike, epsilon: float) -> FloatArray:
    """RDP-simplify every pen-down run of a stroke-3 sketch (the Quick, Draw! preprocessing)."""
    lines = stroke3_to_polylines(strokes)
    return polylines_to_stroke3([rdp(line, epsilon) for line in lines])


def quickdraw_lines(polylines: Sequence[ArrayLike], side: float = 255.0,
                    epsilon: float = 2.0) -> list[FloatArray]:
    """Absolute polylines as Quick, Draw!'s *simplified* files hold drawings (see
    :func:`quickdraw_style`): aligned to the top-left, the longer side scaled to ``side``,
    points rounded to integers, repeated points dropped, each polyline RDP-simplified."""
    lines = [np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in polylines]
    lines = [p for p in lines if len(p)]
    if not lines:
        return []
    points = np.concatenate(lines)
    low = points.min(axis=0)
    extent = float((points.max(axis=0) - low).max())
    scale = side / extent if extent > 0 else 1.0
    out = []
    for line in lines:
        pts = np.round((line - low) * scale)
        keep = np.r_[True, np.any(np.diff(pts, axis=0) != 0, axis=1)]  # drop repeated points
        out.append(rdp(pts[keep], epsilon))
    return out


def quickdraw_style(strokes: ArrayLike, side: float = 255.0, epsilon: float = 2.0) -> FloatArray:
    """A sketch as Quick, Draw!'s *simplified* files hold drawings: aligned to the top-left,
    scaled so the longer side is ``side`` (255), points rounded to integers, every stroke
    RDP-simplified with ``epsilon`` (2.0). The first row moves from the origin to the first
    point, as in a drawing read from ``.ndjson``."""
    out = quickdraw_lines(stroke3_to_polylines(strokes), side, epsilon)
    if not out:
        return np.zeros((0, 3), dtype=np.float32)
    return polylines_to_stroke3(out)


def translate(strokes: ArrayLike, dx: float, dy: float) -> FloatArray:
    """Shift a stroke-3 sketch by moving its first point (all later offsets unchanged)."""
    out = as_stroke3(strokes)
    if len(out):
        out[0, 0] += dx
        out[0, 1] += dy
    return out


def concat(first: ArrayLike, second: ArrayLike) -> FloatArray:
    """Append ``second`` (offsets relative to the last point of ``first``) to ``first``.

    The last row of ``first`` is given ``lift = 1`` so that ``second`` starts with a move.
    """
    a, b = as_stroke3(first), as_stroke3(second)
    if len(a):
        a[-1, 2] = 1.0
    return np.concatenate([a, b], axis=0)


def check_finite(strokes: ArrayLike, max_abs: float = 1e5) -> FloatArray:
    """Return strokes as float32, raising ValueError on NaN/inf or offsets beyond ``max_abs``."""
    arr = np.array(strokes, dtype=np.float64, copy=True)
    if arr.size and not np.all(np.isfinite(arr)):
        raise ValueError("sketch holds NaN or infinite values")
    if arr.size and np.abs(arr[..., 0:2]).max() > max_abs:
        raise ValueError(f"sketch has an offset beyond {max_abs:g} (absurd for a drawing)")
    return arr.astype(np.float32)
