"""Seed shapes: the simple figures a drawing starts from, as stroke-3 in pixels.

Every shape is a pure, deterministic function of ``size`` (pixels across, about the scale of
a Quick, Draw! sketch) and ``points`` (how finely the lines are sampled). Coordinates follow
the image convention: ``x`` grows to the right, ``y`` grows *down*. The shape is centred on
the origin; its first row is the pen-up move from the origin to the shape's first point (the
pen starts up, see :mod:`vinci_cli.sketch.strokes`), and every pen-down run ends with ``lift = 1``.

Besides the basic figures, the ``fragment-*`` shapes are open line fragments in the spirit of
the "incomplete figures" activity of the Torrance Tests of Creative Thinking (Figural): each
leaves a gap for the drawer to complete. ``egg`` is the jellybean / egg shape of the
"picture construction" activity and ``parallel-lines`` the pair of lines of the "lines"
activity.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping
from types import MappingProxyType

import numpy as np

from vinci_cli import limits
from vinci_cli.errors import InputError
from vinci_cli.sketch.strokes import FloatArray, polylines_to_stroke3

DEFAULT_SIZE = 100.0
"""Pixels across: Quick, Draw! simplified drawings span about 0–255, sketch-rnn crops ~100."""

Polyline = np.ndarray
_Builder = Callable[[float, int | None], list[Polyline]]


def _curve(fn: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], n: int) -> Polyline:
    """Sample a parametric curve ``fn(t)``, ``t`` in [0, 1], at ``n`` points."""
    t = np.linspace(0.0, 1.0, max(int(n), 2))
    x, y = fn(t)
    return np.column_stack([x, y])


def _polygon(vertices: list[tuple[float, float]], n: int | None) -> Polyline:
    """A polyline through ``vertices``; with ``n``, edges are subdivided to about ``n`` points.

    Subdivision is by length and always keeps the vertices, so corners stay sharp.
    """
    v = np.asarray(vertices, dtype=np.float64)
    if n is None or n <= len(v):
        return v
    lengths = np.hypot(*np.diff(v, axis=0).T)
    extra = n - len(v)
    share = np.floor(extra * lengths / lengths.sum()).astype(int)
    # Hand the rounding remainder to the longest edges so the total is exactly n.
    for i in np.argsort(-lengths)[: extra - int(share.sum())]:
        share[i] += 1
    parts = []
    for (a, b), k in zip(itertools.pairwise(v), share, strict=True):
        t = np.linspace(0.0, 1.0, k + 2)[:-1, None]
        parts.append(a + t * (b - a))
    parts.append(v[-1:])
    return np.concatenate(parts)


def _circle(size: float, n: int | None) -> list[Polyline]:
    r = size / 2
    # Start at the top and go clockwise on screen, the way most people draw a circle.
    return [
        _curve(
            lambda t: (r * np.sin(2 * np.pi * t), -r * np.cos(2 * np.pi * t)),
            n or 49,
        )
    ]


def _square(size: float, n: int | None) -> list[Polyline]:
    h = size / 2
    return [_polygon([(-h, -h), (h, -h), (h, h), (-h, h), (-h, -h)], n)]


def _triangle(size: float, n: int | None) -> list[Polyline]:
    # Equilateral, ``size`` wide, centred on its bounding box.
    h = size * math.sqrt(3) / 2
    top, base = -h / 2, h / 2
    return [_polygon([(0, top), (size / 2, base), (-size / 2, base), (0, top)], n)]


def _line(size: float, n: int | None) -> list[Polyline]:
    h = size / 2
    return [_polygon([(-h, 0), (h, 0)], n)]


def _zigzag(size: float, n: int | None) -> list[Polyline]:
    teeth = 4
    h, a = size / 2, size / 5
    xs = np.linspace(-h, h, 2 * teeth + 1)
    ys = np.where(np.arange(len(xs)) % 2 == 0, a, -a)
    return [_polygon(list(zip(xs, ys, strict=True)), n)]


def _arc(size: float, n: int | None) -> list[Polyline]:
    # The upper half of a circle, drawn left to right (a rainbow).
    r = size / 2
    return [
        _curve(
            lambda t: (-r * np.cos(np.pi * t), r / 2 - r * np.sin(np.pi * t)),
            n or 25,
        )
    ]


def _spiral(size: float, n: int | None) -> list[Polyline]:
    # Archimedean spiral r = R * t, three turns, from the centre outwards.
    r, turns = size / 2, 3.0
    return [
        _curve(
            lambda t: (
                r * t * np.sin(2 * np.pi * turns * t),
                -r * t * np.cos(2 * np.pi * turns * t),
            ),
            n or 109,
        )
    ]


def _parallel_lines(size: float, n: int | None) -> list[Polyline]:
    # Two vertical lines, as in the TTCT "lines" activity.
    h, gap = size / 2, size * 0.2
    each = None if n is None else max(2, n // 2)
    return [_polygon([(-gap, -h), (-gap, h)], each), _polygon([(gap, -h), (gap, h)], each)]


def _egg(size: float, n: int | None) -> list[Polyline]:
    # An egg / jellybean: an ellipse ``size`` tall whose top is narrower than its bottom.
    h, w = size / 2, size * 0.36

    def fn(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a = 2 * np.pi * t
        return w * np.sin(a) * (1 - 0.18 * np.cos(a)), -h * np.cos(a)

    return [_curve(fn, n or 49)]


def _fragment_hook(size: float, n: int | None) -> list[Polyline]:
    # A "J": a vertical stroke that curls up at the bottom, left open.
    h = size / 2
    k = n or 21
    stem = np.column_stack([np.full(k // 2, h * 0.3), np.linspace(-h, h * 0.3, k // 2)])
    hook = _curve(
        lambda t: (h * 0.3 * np.cos(np.pi * t), h * 0.3 + h * 0.5 * np.sin(np.pi * t)),
        k - k // 2 + 1,
    )[1:]
    return [np.concatenate([stem, hook])]


def _fragment_wave(size: float, n: int | None) -> list[Polyline]:
    # One and a half periods of a sine wave.
    h, a = size / 2, size / 6
    return [_curve(lambda t: (-h + size * t, -a * np.sin(3 * np.pi * t)), n or 31)]


def _fragment_corner(size: float, n: int | None) -> list[Polyline]:
    # Two strokes that nearly meet at a right angle, with a gap where the corner would be.
    h, gap = size / 2, size * 0.12
    each = None if n is None else max(2, n // 2)
    return [
        _polygon([(-h, -h), (-h, h - gap)], each),
        _polygon([(-h + gap, h), (h, h)], each),
    ]


def _fragment_loop(size: float, n: int | None) -> list[Polyline]:
    # A prolate cycloid arc: rises from the bottom left, loops once at the top and comes
    # down to the bottom right, open at both ends.
    k = 2.2  # > 1 makes the loop
    span_x, span_y = 2 * np.pi, 2 * k  # extent of x = t - k sin t and y = -k cos t

    def fn(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u = np.pi * (2 * t - 1)
        x, y = u - k * np.sin(u), -k * np.cos(u)
        return size * x / span_x, size * 0.8 * y / span_y

    return [_curve(fn, n or 49)]


def _fragment_dots(size: float, n: int | None) -> list[Polyline]:
    # A row of short dashes along a gentle arc: a dotted guide line.
    k = n or 7
    r = size / 2
    dash = size * 0.03
    xs = np.linspace(-r, r, max(k, 2))
    ys = 0.25 * r * (xs / r) ** 2
    return [np.array([[x - dash, y], [x + dash, y]]) for x, y in zip(xs, ys, strict=True)]


def _fragment_open_circle(size: float, n: int | None) -> list[Polyline]:
    # A circle with a gap of 60 degrees at the top right (a "C" turned).
    r = size / 2
    a0, a1 = np.deg2rad(40), np.deg2rad(340)
    return [
        _curve(
            lambda t: (r * np.sin(a0 + (a1 - a0) * t), -r * np.cos(a0 + (a1 - a0) * t)),
            n or 41,
        )
    ]


def _fragment_steps(size: float, n: int | None) -> list[Polyline]:
    # A staircase of three steps rising to the right, open at both ends.
    h = size / 2
    s = size / 3
    v = [(-h, h)]
    for i in range(3):
        x, y = -h + i * s, h - i * s
        v += [(x, y - s), (x + s, y - s)]
    return [_polygon(v, n)]


def _fragment_brackets(size: float, n: int | None) -> list[Polyline]:
    # Two arcs facing each other, "( )", with the space between them open.
    h = size / 2
    k = None if n is None else max(2, n // 2)

    def side(sign: float) -> Polyline:
        return _curve(
            lambda t: (
                sign * (h * 0.2 + h * 0.3 * np.sin(np.pi * t)),
                -h + size * t,
            ),
            k or 15,
        )

    return [side(-1.0), side(1.0)]


def _fragment_angle(size: float, n: int | None) -> list[Polyline]:
    # A chevron "^" whose right arm stops short, leaving it open.
    h = size / 2
    return [_polygon([(-h, h * 0.6), (0, -h * 0.6), (h * 0.5, 0)], n)]


_SHAPES: dict[str, tuple[str, _Builder]] = {
    "circle": ("a closed circle, size across, drawn clockwise from the top", _circle),
    "square": ("a closed axis-aligned square with sides of size", _square),
    "triangle": ("a closed equilateral triangle, size wide, apex up", _triangle),
    "line": ("a horizontal straight line of length size", _line),
    "zigzag": ("a zigzag of four teeth, size wide", _zigzag),
    "arc": ("the upper half of a circle (a rainbow), size across", _arc),
    "spiral": ("an Archimedean spiral of three turns from the centre out", _spiral),
    "parallel-lines": ("two vertical parallel lines (TTCT 'lines' activity)", _parallel_lines),
    "egg": ("an egg / jellybean, size tall (TTCT 'picture construction')", _egg),
    "fragment-hook": ("incomplete figure: a 'J' hook, open at the top", _fragment_hook),
    "fragment-wave": ("incomplete figure: one and a half periods of a wave", _fragment_wave),
    "fragment-corner": ("incomplete figure: a right angle with a gap at the corner",
                        _fragment_corner),
    "fragment-loop": ("incomplete figure: a ribbon loop, open at both ends", _fragment_loop),
    "fragment-dots": ("incomplete figure: a dotted arc of short dashes", _fragment_dots),
    "fragment-open-circle": ("incomplete figure: a circle with a 60-degree gap",
                             _fragment_open_circle),
    "fragment-steps": ("incomplete figure: a staircase of three steps", _fragment_steps),
    "fragment-brackets": ("incomplete figure: two arcs facing each other, '( )'",
                          _fragment_brackets),
    "fragment-angle": ("incomplete figure: a chevron with one short arm", _fragment_angle),
}

SEED_SHAPES: Mapping[str, str] = MappingProxyType({k: v[0] for k, v in _SHAPES.items()})
"""Read-only mapping of every seed-shape name to a one-line description."""


def seed_shape_names() -> list[str]:
    """The names of all seed shapes, in their documented order."""
    return list(_SHAPES)


def seed_shape(name: str, size: float = DEFAULT_SIZE, points: int | None = None) -> FloatArray:
    """The seed shape ``name`` as float32 stroke-3 ``(N, 3)`` in pixels.

    ``size`` is the shape's extent in pixels (its width, or height for tall shapes);
    ``points`` the number of sample points of each figure (``None``: the shape's own
    default; polygons keep their corners, multi-stroke shapes share it between strokes).
    Raises :class:`InputError` for an unknown name (the message lists the valid names) and
    for a non-positive size or fewer than 2 points.
    """
    if name not in _SHAPES:
        raise InputError(
            f"unknown seed shape {name!r}; valid names: {', '.join(seed_shape_names())}"
        )
    if not (math.isfinite(size) and size > 0):
        raise InputError(f"seed shape size must be a positive number of pixels, got {size}")
    if points is not None and points < 2:
        raise InputError(f"seed shape points must be at least 2, got {points}")
    limits.check("seed_size", size, "seed shape size")
    if points is not None:
        limits.check("sketch_rows", points, "seed shape points", what="points")
    return polylines_to_stroke3(_SHAPES[name][1](float(size), points))


BLANK = "blank"
"""The seed spec of an empty page (a training episode that starts from nothing)."""


def seed_spec(spec: str) -> FloatArray:
    """A seed from a spec: ``blank`` (no rows), ``NAME`` (at the default size) or
    ``NAME@SIZE`` (``SIZE`` pixels across, e.g. ``egg@160`` as the Torrance battery draws
    it). Raises :class:`InputError` naming the spec."""
    if spec == BLANK:
        return np.zeros((0, 3), dtype=np.float32)
    name, at, size = spec.partition("@")
    if not at:
        return seed_shape(name)
    try:
        value = float(size)
    except ValueError:
        raise InputError(f"seed shape {spec!r}: the size after '@' must be a number of "
                         "pixels") from None
    return seed_shape(name, value)
