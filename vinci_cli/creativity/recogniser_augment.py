"""Random changes to a training drawing for the recogniser (:mod:`recogniser_train`).

Each time the training sees a teacher sample or a human negative it draws a changed copy
(:func:`augment`): truncated to its first rows, whole strokes dropped, optionally smoothed
or bent (:func:`warp`), then stretched, rotated and mirrored (:func:`transform`). The
"none" items are :func:`partial` drawings and random scribbles (:func:`scribble`). The
geometry is in pure functions; every random draw comes from the generator passed in, and
an option that is off draws nothing, so trainings made before it repeat.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vinci_cli.errors import InputError
from vinci_cli.sketch.strokes import as_stroke3, smooth_polyline, stroke3_to_polylines

Polylines = list[NDArray[np.float64]]


@dataclass(frozen=True)
class Augment:
    """The random changes made to a training drawing each time it is seen."""

    flip: float = 0.5
    """Probability of mirroring the drawing left-right."""
    rotation: float = 15.0
    """Largest rotation either way, degrees."""
    aspect: float = 0.15
    """The x/y scales are ``exp(±a)`` apart at most (``x·e^u``, ``y·e^−u``, ``|u| ≤ a``)."""
    stroke_drop: float = 0.1
    """Probability of dropping each whole stroke (drawings of 3 strokes or more; one stays)."""
    truncate: float = 0.3
    """Probability of keeping only the first rows of the drawing."""
    truncate_min: float = 0.65
    """A truncated drawing keeps a uniform share of its rows in ``[truncate_min, 1]``."""
    partial: tuple[float, float] = (0.10, 0.35)
    """A "none" partial drawing is this share of the rows of a teacher sample."""
    smooth: float = 0.0
    """Probability of smoothing every stroke once (:func:`smooth_polyline`). The teachers'
    strokes are jaggier than people's: a mean turn of 0.91 rad a vertex at τ 1 (0.73 at
    τ 0.4) against 0.68 in people's drawings of other classes; one pass gives 0.61. Off by
    default so the recognisers trained before it repeat."""
    warp: float = 0.0
    """Largest amplitude of a smooth bend of the whole drawing (:func:`warp`), as a share of
    its size: people draw a class with other proportions than its teacher (a rhinoceros
    longer, a toothbrush thicker), and a bend changes proportions where a rotation or
    stretch cannot. 0 (off) draws nothing, so the recognisers trained before it repeat."""

    def __post_init__(self) -> None:
        for name in ("flip", "stroke_drop", "truncate", "smooth"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise InputError(f"{name} must be a probability in [0, 1], got "
                                 f"{getattr(self, name)}")
        if not 0.0 <= self.warp <= 0.5:
            raise InputError(f"warp must be in [0, 0.5], got {self.warp}")


def transform(lines: Polylines, angle_deg: float, log_aspect: float,
              mirror: bool = False) -> Polylines:
    """Mirror left-right (``mirror``), stretch x by ``e^a``, y by ``e^−a``, and rotate by
    ``angle_deg`` (pure)."""
    t = math.radians(angle_deg)
    rot = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    sx = -math.exp(log_aspect) if mirror else math.exp(log_aspect)
    m = rot @ np.diag([sx, math.exp(-log_aspect)])
    return [np.asarray(p, dtype=np.float64) @ m.T for p in lines]


def warp(lines: Polylines, amplitude: float, cycles: tuple[float, float],
         phases: tuple[float, float]) -> Polylines:
    """Bend a drawing smoothly (pure): with ``(u, v)`` a point's place in the drawing's
    bounding square of side ``L`` (0..1), x moves by ``amplitude·L·sin(2π(cx·v + φx))`` and
    y by ``amplitude·L·sin(2π(cy·u + φy))`` — a low-frequency cousin of the elastic
    distortions of Simard et al. (2003), in stroke space so lines stay lines."""
    pts = [np.asarray(p, dtype=np.float64) for p in lines]
    if not pts or amplitude == 0:
        return pts
    allp = np.concatenate(pts)
    lo = allp.min(axis=0)
    side = float(max((allp.max(axis=0) - lo).max(), 1e-9))
    out = []
    for p in pts:
        u, v = (p[:, 0] - lo[0]) / side, (p[:, 1] - lo[1]) / side
        q = p.copy()
        q[:, 0] += amplitude * side * np.sin(2 * np.pi * (cycles[0] * v + phases[0]))
        q[:, 1] += amplitude * side * np.sin(2 * np.pi * (cycles[1] * u + phases[1]))
        out.append(q)
    return out


def augment(strokes: NDArray[np.float32], rng: np.random.Generator, aug: Augment) -> Polylines:
    """A randomly changed copy of a stroke-3 drawing, as absolute polylines."""
    s3 = as_stroke3(strokes)
    if len(s3) > 2 and rng.random() < aug.truncate:
        s3 = s3[:max(2, math.ceil(rng.uniform(aug.truncate_min, 1.0) * len(s3)))]
    lines = stroke3_to_polylines(s3)
    if len(lines) >= 3:
        keep = rng.random(len(lines)) >= aug.stroke_drop
        if not keep.any():
            keep[int(rng.integers(len(lines)))] = True
        lines = [p for p, k in zip(lines, keep, strict=True) if k]
    if aug.smooth > 0 and rng.random() < aug.smooth:  # no draw when off: old runs repeat
        lines = [smooth_polyline(p) for p in lines]
    if aug.warp > 0:  # no draw when off: old runs repeat
        c, ph = rng.uniform(0.5, 1.5, 2), rng.uniform(0.0, 1.0, 2)
        lines = warp(lines, float(rng.uniform(0.0, aug.warp)), (c[0], c[1]), (ph[0], ph[1]))
    return transform(lines, rng.uniform(-aug.rotation, aug.rotation),
                     rng.uniform(-aug.aspect, aug.aspect), bool(rng.random() < aug.flip))


def partial(strokes: NDArray[np.float32], rng: np.random.Generator, aug: Augment) -> Polylines:
    """The first 10–35 % (``aug.partial``) of the rows of a drawing, rotated and stretched."""
    s3 = as_stroke3(strokes)
    lo, hi = aug.partial
    s3 = s3[:max(1, round(rng.uniform(lo, hi) * len(s3)))]
    return transform(stroke3_to_polylines(s3), rng.uniform(-aug.rotation, aug.rotation),
                     rng.uniform(-aug.aspect, aug.aspect))


def scribble(rng: np.random.Generator, jitter: bool = False) -> Polylines:
    """A random scribble: smooth random walks, zigzags between random points, or a few
    straight strokes (1–6 strokes, coordinates in a 256-pixel square); with ``jitter``, a
    quarter are instead one jittery walk of 10–80 rows of ``N(0, σ²)`` offsets, σ 5–40 px:
    the strokes of an untrained agent, which a recogniser never shown them names a class."""
    if jitter and rng.random() < 0.25:
        steps = rng.normal(0, rng.uniform(5, 40), (int(rng.integers(10, 81)), 2))
        return [np.vstack([np.zeros((1, 2)), np.cumsum(steps, axis=0)])]
    kind = int(rng.integers(3))
    lines: Polylines = []
    for _ in range(int(rng.integers(1, 7))):
        if kind == 0:  # smooth random walk
            n = int(rng.integers(5, 60))
            heading = rng.uniform(0, 2 * math.pi) + np.cumsum(rng.normal(0, 0.5, n))
            step = rng.uniform(2, 12)
            xy = np.cumsum(np.column_stack([np.cos(heading), np.sin(heading)]) * step, axis=0)
            lines.append(xy + rng.uniform(0, 256, 2))
        elif kind == 1:  # zigzag between random points
            lines.append(rng.uniform(0, 256, (int(rng.integers(3, 12)), 2)))
        else:  # a straight stroke
            lines.append(rng.uniform(0, 256, (2, 2)))
    return lines
