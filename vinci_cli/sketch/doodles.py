"""Vinci's own procedural doodle data set (faces, suns, flowers, houses, fish …).

Each class is a small program that composes strokes the way a person draws the thing —
the outline first, then the parts, each stroke in a natural direction — in a unit frame
(y points down, the doodle roughly inside ``[-1, 1]²``). A doodle is then varied at random:
part placement and proportions in the class program, a global scale, aspect and rotation,
a smooth hand-like wobble along every stroke, and the Quick, Draw! preprocessing (RDP
simplification with ε = 2 px, integer pixels). Many classes start from a seed shape (a face,
a sun, a flower and a cat start with a circle, a house with a square, a boat with a line, a
fish with an egg, a snail with a spiral), so a model trained on them continues seed shapes
into doodles.

The result is stroke-3 in pixels; :func:`doodle_dataset` gives train/valid/test splits in
the structure of a sketch-rnn ``.npz`` file (object arrays of int16 ``(N, 3)`` arrays).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from vinci_cli.sketch import strokes as S

Poly = NDArray[np.float64]
Builder = Callable[[np.random.Generator], list[Poly]]

RDP_EPSILON = 2.0
"""Quick, Draw!'s simplification tolerance in pixels."""

DENSE_FIRST_PROB = 0.5
"""Share of doodles whose first stroke is densely sampled (5–9 px steps) instead of RDP'd."""


class Doodles(NamedTuple):
    """Generated doodles: stroke-3 pixel sketches, their class index, the class names."""

    sketches: list[NDArray[np.float32]]
    labels: NDArray[np.int64]
    classes: tuple[str, ...]


# --------------------------------------------------------------------------- primitives


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _ellipse(
    cx: float,
    cy: float,
    rx: float,
    ry: float,
    start: float,
    sweep: float,
    n: int = 48,
) -> Poly:
    """Points on an elliptic arc from angle ``start`` through ``sweep`` radians."""
    t = start + np.linspace(0.0, sweep, max(2, int(n * abs(sweep) / (2 * math.pi)) + 2))
    return np.column_stack([cx + rx * np.cos(t), cy + ry * np.sin(t)])


def _loop(rng: np.random.Generator, cx: float, cy: float, rx: float, ry: float) -> Poly:
    """A hand-drawn closed ellipse: random start, either direction, a little over/undershoot."""
    # People often start a circle at the top; either direction is common.
    start = -math.pi / 2 + rng.normal(0.0, 0.3) if rng.random() < 0.5 else _u(rng, 0, 2 * math.pi)
    direction = -1.0 if rng.random() < 0.5 else 1.0
    sweep = direction * (2 * math.pi + _u(rng, -0.12, 0.35))
    return _ellipse(cx, cy, rx, ry, start, sweep)


def _line(*points: Sequence[float]) -> Poly:
    return np.asarray(points, dtype=np.float64).reshape(-1, 2)


def _dot(rng: np.random.Generator, cx: float, cy: float, r: float) -> Poly:
    """An eye or a dot: a tiny circle or a short dash."""
    if rng.random() < 0.5:
        return _loop(rng, cx, cy, r, r)
    a = _u(rng, 0, math.pi)
    d = 0.5 * r * np.array([math.cos(a), math.sin(a)])
    return _line((cx - d[0], cy - d[1]), (cx + d[0], cy + d[1]))


def _jit(rng: np.random.Generator, scale: float, *xy: float) -> tuple[float, ...]:
    """``xy`` moved by normal jitter of std ``scale``."""
    return tuple(float(v + rng.normal(0.0, scale)) for v in xy)


def _resample(poly: Poly, spacing: float) -> Poly:
    """Points every ``spacing`` along the polyline (its corners kept)."""
    if len(poly) < 2:
        return poly
    out = [poly[:1]]
    for a, b in itertools.pairwise(poly):
        length = float(np.hypot(*(b - a)))
        k = max(1, math.ceil(length / spacing))
        t = np.linspace(0.0, 1.0, k + 1)[1:, None]
        out.append(a + t * (b - a))
    return np.concatenate(out, axis=0)


def _wobble(poly: Poly, rng: np.random.Generator, amount: float) -> Poly:
    """Smooth hand tremor: a sum of low-frequency sines displacing points sideways."""
    if len(poly) < 3 or amount <= 0:
        return poly
    seg = np.hypot(*np.diff(poly, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = s[-1]
    if total <= 0:
        return poly
    tangent = np.gradient(poly, axis=0)
    norm = np.hypot(tangent[:, 0], tangent[:, 1])[:, None]
    normal = np.column_stack([-tangent[:, 1], tangent[:, 0]]) / np.maximum(norm, 1e-12)
    offset = np.zeros(len(poly))
    for _ in range(3):
        wavelength = _u(rng, 0.6, 2.0)  # in unit-frame lengths: slow drift, not noise
        offset += rng.normal(0.0, amount) * np.sin(2 * math.pi * s / wavelength + _u(rng, 0, 6.3))
    return poly + normal * offset[:, None]


def _rotate(points: Poly, angle: float) -> Poly:
    c, s = math.cos(angle), math.sin(angle)
    return points @ np.array([[c, s], [-s, c]])


def _star_points(rng: np.random.Generator, cx: float, cy: float, r: float, k: int) -> Poly:
    inner = r * _u(rng, 0.38, 0.5)
    angles = -math.pi / 2 + np.arange(2 * k + 1) * math.pi / k
    radii = np.where(np.arange(2 * k + 1) % 2 == 0, r, inner)
    return np.column_stack([cx + radii * np.cos(angles), cy + radii * np.sin(angles)])


# --------------------------------------------------------------------------- classes


def _face(rng: np.random.Generator) -> list[Poly]:
    rx, ry = _u(rng, 0.8, 1.0), _u(rng, 0.85, 1.05)
    parts = [_loop(rng, 0, 0, rx, ry)]
    ey, ex, er = _u(rng, -0.35, -0.15), _u(rng, 0.28, 0.42) * rx, _u(rng, 0.06, 0.13)
    parts += [_dot(rng, -ex, ey, er), _dot(rng, ex, ey, er)]
    if rng.random() < 0.5:  # nose
        parts.append(
            _line(
                _jit(rng, 0.03, 0.0, ey + 0.2),
                _jit(rng, 0.03, -0.08, 0.15),
                _jit(rng, 0.03, 0.04, 0.17),
            )
        )
    mouth_r = _u(rng, 0.3, 0.5)
    mood = rng.random()
    if mood < 0.75:  # smile
        parts.append(
            _ellipse(
                0,
                _u(rng, 0.0, 0.15),
                mouth_r,
                mouth_r * _u(rng, 0.5, 0.9),
                _u(rng, 0.15, 0.5),
                _u(rng, 2.1, 2.8),
                24,
            )
        )
    else:  # straight or surprised mouth
        parts.append(_line((-mouth_r * 0.7, 0.5), _jit(rng, 0.03, mouth_r * 0.7, 0.5)))
    if rng.random() < 0.35:  # hair
        for i in range(int(rng.integers(3, 7))):
            a = -math.pi / 2 + (i - 2.5) * 0.22 + rng.normal(0, 0.05)
            p = (rx * math.cos(a), ry * math.sin(a))
            parts.append(_line(p, (p[0] * 1.25, p[1] * 1.25)))
    return parts


def _sun(rng: np.random.Generator) -> list[Poly]:
    r = _u(rng, 0.4, 0.55)
    parts = [_loop(rng, 0, 0, r, r)]
    n = int(rng.integers(7, 13))
    a0 = _u(rng, 0, 2 * math.pi)
    gap, length = _u(rng, 0.08, 0.18), _u(rng, 0.3, 0.45)
    order = 1 if rng.random() < 0.5 else -1
    for i in range(n):
        a = a0 + order * i * 2 * math.pi / n + rng.normal(0, 0.05)
        r0, r1 = r + gap, r + gap + length * _u(rng, 0.8, 1.2)
        parts.append(
            _line((r0 * math.cos(a), r0 * math.sin(a)), (r1 * math.cos(a), r1 * math.sin(a)))
        )
    if rng.random() < 0.3:  # a smiling sun
        parts += [
            _dot(rng, -0.17, -0.12, 0.04),
            _dot(rng, 0.17, -0.12, 0.04),
            _ellipse(0, 0.02, 0.22, 0.17, 0.4, 2.3, 16),
        ]
    return parts


def _flower(rng: np.random.Generator) -> list[Poly]:
    cy, r = _u(rng, -0.45, -0.3), _u(rng, 0.14, 0.22)
    parts = [_loop(rng, 0, cy, r, r)]
    n = int(rng.integers(5, 9))
    a0 = _u(rng, 0, 2 * math.pi)
    plen, pw = _u(rng, 0.3, 0.45), _u(rng, 0.35, 0.6)
    for i in range(n):
        a = a0 - i * 2 * math.pi / n
        # A petal: a loop leaving the centre's rim and coming back, drawn as one stroke.
        t = np.linspace(-math.pi / 2, math.pi / 2, 14)
        local = np.column_stack([plen * np.cos(t) * 0.5 + plen * 0.5, pw * plen * np.sin(t) * 0.9])
        local = np.vstack([[0, -pw * plen * 0.45], local, [0, pw * plen * 0.45]])
        local[:, 0] += r
        pts = _rotate(local, a) + np.array([0, cy])
        parts.append(pts)
    stem_bottom = (_u(rng, -0.1, 0.1), _u(rng, 0.9, 1.05))
    mid = ((stem_bottom[0]) * 0.5 + rng.normal(0, 0.05), (cy + r + plen + stem_bottom[1]) * 0.5)
    parts.append(_line((0, cy + r + plen * 0.9), mid, stem_bottom))
    for side in (1, -1)[: int(rng.integers(1, 3))]:  # leaves: a lens leaving the stem
        y = _u(rng, 0.4, 0.75)
        length, width = _u(rng, 0.3, 0.45), _u(rng, 0.08, 0.13)
        t = np.linspace(0.0, math.pi, 10)
        upper = np.column_stack([length * (1 - np.cos(t)) / 2, -width * np.sin(t)])
        lower = np.column_stack([length * (1 + np.cos(t)) / 2, width * np.sin(t)])
        leaf = _rotate(np.vstack([upper, lower[1:]]), _u(rng, 0.3, 0.7))
        leaf[:, 0] *= side
        parts.append(leaf + np.array([stem_bottom[0] * 0.5, y]))
    return parts


def _house(rng: np.random.Generator) -> list[Poly]:
    w, h = _u(rng, 0.65, 0.95), _u(rng, 0.55, 0.8)
    top, bottom = 1.0 - 2 * h, 1.0
    body = _line((-w, top), (-w, bottom), (w, bottom), (w, top), (-w, top))
    roll = int(rng.integers(0, 4))  # where along the square the pen starts
    body = np.vstack([body[roll:-1], body[: roll + 1]])
    parts = [body]
    apex = (_u(rng, -0.1, 0.1), top - _u(rng, 0.45, 0.75))
    parts.append(_line((-w - _u(rng, 0, 0.12), top), apex, (w + _u(rng, 0, 0.12), top)))
    dw, dh = _u(rng, 0.14, 0.22), _u(rng, 0.35, 0.55) * (bottom - top)
    dx = _u(rng, -w + dw + 0.1, w - dw - 0.1)
    parts.append(
        _line((dx - dw, bottom), (dx - dw, bottom - dh), (dx + dw, bottom - dh), (dx + dw, bottom))
    )
    if rng.random() < 0.8:  # a window with a cross
        ws = _u(rng, 0.12, 0.2)
        wx = -0.5 * w if dx > 0 else 0.5 * w
        wy = top + 0.45 * (bottom - top) - ws
        parts.append(
            _line(
                (wx - ws, wy - ws),
                (wx + ws, wy - ws),
                (wx + ws, wy + ws),
                (wx - ws, wy + ws),
                (wx - ws, wy - ws),
            )
        )
        if rng.random() < 0.7:
            parts += [_line((wx, wy - ws), (wx, wy + ws)), _line((wx - ws, wy), (wx + ws, wy))]
    if rng.random() < 0.4:  # chimney
        cx = _u(rng, 0.35, 0.6) * w
        slope_y = top - (top - apex[1]) * (1 - cx / (w + 0.05))
        parts.append(
            _line(
                (cx, slope_y),
                (cx, slope_y - 0.3),
                (cx + 0.15, slope_y - 0.3),
                (cx + 0.15, slope_y + 0.1),
            )
        )
    return parts


def _fish(rng: np.random.Generator) -> list[Poly]:
    L, H = _u(rng, 0.7, 0.9), _u(rng, 0.35, 0.55)
    face_right = rng.random() < 0.5
    sgn = 1.0 if face_right else -1.0
    parts = [_loop(rng, 0.0, 0.0, L, H)]  # an egg-like body
    tail_x = -sgn * L * 0.95
    tw, th = _u(rng, 0.25, 0.4), _u(rng, 0.3, 0.45)
    parts.append(
        _line((tail_x, 0.0), (tail_x - sgn * tw, -th), (tail_x - sgn * tw, th), (tail_x, 0.0))
    )
    parts.append(_dot(rng, sgn * L * 0.55, -H * 0.25, 0.05))
    if rng.random() < 0.6:  # gill
        parts.append(
            _ellipse(
                sgn * L * 0.3, 0, 0.15, H * 0.6, -0.9 if face_right else math.pi - 0.9, 1.8, 12
            )
        )
    if rng.random() < 0.4:  # a top fin
        parts.append(
            _line((-sgn * 0.2, -H * 0.95), (-sgn * 0.05, -H * 1.5), (sgn * 0.25, -H * 0.95))
        )
    return parts


def _tree(rng: np.random.Generator) -> list[Poly]:
    tw = _u(rng, 0.1, 0.18)
    ty = _u(rng, 0.05, 0.25)
    parts = [_line((-tw, 1.0), (-tw * 0.9, ty)), _line((tw, 1.0), (tw * 0.9, ty))]
    cr, ccy = _u(rng, 0.55, 0.75), ty - _u(rng, 0.45, 0.6)
    if rng.random() < 0.6:  # a scalloped (cloud) crown
        bumps = int(rng.integers(6, 10))
        a0 = math.pi / 2 + 0.5
        pts = []
        for i in range(bumps):
            a, b = a0 + i * (2 * math.pi - 1.0) / bumps, a0 + (i + 1) * (2 * math.pi - 1.0) / bumps
            t = np.linspace(0, 1, 8)
            ang = a + (b - a) * t
            bulge = cr * (1 + 0.22 * np.sin(math.pi * t))
            pts.append(np.column_stack([bulge * np.cos(ang), ccy + bulge * np.sin(ang) * 0.85]))
        parts.append(np.concatenate(pts))
    else:
        parts.append(_loop(rng, 0, ccy, cr, cr * 0.85))
    if rng.random() < 0.4:  # apples
        for _ in range(int(rng.integers(2, 5))):
            parts.append(
                _loop(rng, _u(rng, -0.5, 0.5) * cr, ccy + _u(rng, -0.4, 0.4) * cr, 0.07, 0.07)
            )
    return parts


def _car(rng: np.random.Generator) -> list[Poly]:
    L, h = _u(rng, 0.9, 1.0), _u(rng, 0.25, 0.35)
    base, roof = 0.3, 0.3 - h - _u(rng, 0.3, 0.45)
    c0, c1 = _u(rng, -0.55, -0.35), _u(rng, 0.3, 0.5)
    body = _line(
        (-L, base),
        (-L, base - h),
        (c0, base - h),
        (c0 + 0.2, roof),
        (c1 - 0.15, roof),
        (c1 + 0.1, base - h),
        (L, base - h + 0.05),
        (L, base),
        (-L, base),
    )
    parts = [body]
    wr = _u(rng, 0.16, 0.22)
    for wx in (-L * 0.55, L * 0.55):
        parts.append(_loop(rng, wx, base + wr * 0.3, wr, wr))
    if rng.random() < 0.7:  # windows
        parts.append(
            _line(
                (c0 + 0.25, roof + 0.08),
                (c0 + 0.25, base - h - 0.02),
                (c1 - 0.05, base - h - 0.02),
                (c1 - 0.17, roof + 0.08),
                (c0 + 0.25, roof + 0.08),
            )
        )
    return parts


def _cat(rng: np.random.Generator) -> list[Poly]:
    r = _u(rng, 0.6, 0.75)
    cy = _u(rng, -0.1, 0.1)
    parts = [_loop(rng, 0, cy, r, r * _u(rng, 0.85, 1.0))]
    for side in (-1, 1):  # ears
        a1, a2 = -math.pi / 2 + side * 0.35, -math.pi / 2 + side * 1.05
        p1 = (r * math.cos(a1), cy + r * math.sin(a1))
        p2 = (r * math.cos(a2), cy + r * math.sin(a2))
        tip = (side * r * _u(rng, 0.65, 0.85), cy - r * _u(rng, 1.35, 1.6))
        parts.append(_line(p1, tip, p2))
    ex, ey = r * _u(rng, 0.3, 0.42), cy - r * _u(rng, 0.1, 0.25)
    parts += [_dot(rng, -ex, ey, 0.07), _dot(rng, ex, ey, 0.07)]
    ny = cy + r * 0.15
    parts.append(_line((-0.06, ny), (0.06, ny), (0.0, ny + 0.07), (-0.06, ny)))
    if rng.random() < 0.6:  # mouth
        parts.append(_line((-0.14, ny + 0.2), (0.0, ny + 0.12), (0.14, ny + 0.2)))
    for side in (-1, 1):  # whiskers, drawn outward
        for k in range(int(rng.integers(2, 4))):
            y0 = ny + 0.04 * (k - 1)
            parts.append(
                _line((side * 0.18, y0), (side * r * _u(rng, 1.05, 1.3), y0 + 0.12 * (k - 1)))
            )
    return parts


def _star(rng: np.random.Generator) -> list[Poly]:
    k = 5 if rng.random() < 0.85 else 6
    if rng.random() < 0.5:  # the outline star, one stroke
        return [_star_points(rng, 0, 0, 1.0, k)]
    # the pentagram, one stroke without lifting the pen
    angles = -math.pi / 2 + np.arange(6) * 4 * math.pi / 5
    return [np.column_stack([np.cos(angles), np.sin(angles)])]


def _boat(rng: np.random.Generator) -> list[Poly]:
    w, d = _u(rng, 0.8, 1.0), _u(rng, 0.25, 0.35)
    deck = 0.35
    parts = [_line((-w, deck), (w, deck))]  # the deck line first
    parts.append(
        _line(
            (-w, deck),
            (-w * _u(rng, 0.6, 0.75), deck + d),
            (w * _u(rng, 0.6, 0.75), deck + d),
            (w, deck),
        )
    )
    mx, top = _u(rng, -0.15, 0.1), deck - _u(rng, 1.1, 1.3)
    parts.append(_line((mx, deck), (mx, top)))
    parts.append(_line((mx, top + 0.05), (mx + _u(rng, 0.5, 0.7), deck - 0.12), (mx, deck - 0.12)))
    if rng.random() < 0.5:  # jib sail
        parts.append(
            _line((mx, top + 0.2), (mx - _u(rng, 0.35, 0.5), deck - 0.12), (mx, deck - 0.12))
        )
    if rng.random() < 0.5:  # waves
        xs = np.linspace(-1.0, 1.0, 9)
        ys = deck + d + 0.15 + 0.07 * np.where(np.arange(9) % 2 == 0, 1, -1)
        parts.append(np.column_stack([xs, ys]))
    return parts


def _snail(rng: np.random.Generator) -> list[Poly]:
    turns = _u(rng, 2.2, 3.0)
    r = _u(rng, 0.5, 0.65)
    t = np.linspace(0.0, turns * 2 * math.pi, int(turns * 30))
    rad = r * t / t[-1]
    cx, cy = 0.1, -0.15
    shell = np.column_stack([cx + rad * np.cos(-t), cy + rad * np.sin(-t)])
    parts = [shell]
    foot = cy + r * 0.95
    parts.append(
        _line(
            (cx + r, foot),
            (-0.95, foot),
            (-1.0, foot - 0.25),
            (-0.8, foot - 0.3),
            (cx - r * 0.9, foot - 0.15),
        )
    )
    parts += [
        _line((-0.9, foot - 0.28), (-1.05, foot - 0.6)),
        _line((-0.82, foot - 0.3), (-0.72, foot - 0.62)),
    ]
    return parts


def _cloud_rain(rng: np.random.Generator) -> list[Poly]:
    bumps = int(rng.integers(3, 6))
    half, low = _u(rng, 0.6, 0.8), _u(rng, 0.2, 0.3)
    xs = np.linspace(-half - low, half + low, bumps + 1) + np.concatenate(
        [[0.0], rng.normal(0.0, 0.04, bumps - 1), [0.0]]
    )
    pts = [_ellipse(-half, 0.0, low, low, math.pi / 2, math.pi / 2, 12)]  # the round left end
    for a, b in itertools.pairwise(xs):
        rr = (b - a) / 2
        pts.append(_ellipse((a + b) / 2, 0.0, rr, rr * _u(rng, 1.2, 1.9), math.pi, math.pi, 14))
    pts.append(_ellipse(half, 0.0, low, low, 0.0, math.pi / 2, 12))
    pts.append(_line((half, low), (-half, low)))
    outline = np.concatenate(pts)
    parts = [outline]
    for _ in range(int(rng.integers(3, 7))):
        x, y = _u(rng, -0.6, 0.6), _u(rng, low + 0.15, low + 0.3)
        parts.append(_line((x, y), (x - 0.08, y + _u(rng, 0.2, 0.35))))
    return parts


CLASSES: dict[str, Builder] = {
    "face": _face,
    "sun": _sun,
    "flower": _flower,
    "house": _house,
    "fish": _fish,
    "tree": _tree,
    "car": _car,
    "cat": _cat,
    "star": _star,
    "boat": _boat,
    "snail": _snail,
    "cloud": _cloud_rain,
}
"""Every doodle class, in label order."""


# --------------------------------------------------------------------------- assembly


def _to_pixels(parts: list[Poly], rng: np.random.Generator) -> NDArray[np.float32]:
    """Vary one doodle (scale, aspect, rotation, wobble) and make it Quick, Draw!-like stroke-3."""
    size = _u(rng, 55.0, 110.0)  # pixels per unit: doodles 110–220 px across
    aspect = math.exp(rng.normal(0.0, 0.1))
    angle = rng.normal(0.0, math.radians(7))
    shear = rng.normal(0.0, 0.06)
    wobble = _u(rng, 0.003, 0.012)
    m = np.array([[aspect, 0.0], [shear, 1.0 / aspect]]) @ np.array(
        [[math.cos(angle), math.sin(angle)], [-math.sin(angle), math.cos(angle)]]
    )
    # Half of the doodles draw their first stroke slowly (densely sampled, as the seed
    # shapes are), so that a model trained on them continues a dense seed stroke.
    dense_first = rng.random() < DENSE_FIRST_PROB
    lines = []
    for i, part in enumerate(parts):
        pts = _wobble(_resample(part, 0.04), rng, wobble)
        pts = (pts @ m) * size
        if i == 0 and dense_first:
            line = _resample(S.rdp(pts, 0.5).astype(np.float64), _u(rng, 5.0, 9.0))
        else:
            line = S.rdp(pts, RDP_EPSILON).astype(np.float64)
        line = np.round(line)
        keep = np.concatenate([[True], np.any(np.diff(line, axis=0) != 0, axis=1)])
        line = line[keep]
        if len(line) == 1:  # a dot: keep a visible 1-px dash
            line = np.vstack([line, line + np.array([1.0, 0.0])])
        lines.append(line)
    # As the seed shapes: the doodle is centred on the origin and row 0 is the pen-up move
    # from there to its first point.
    every = np.concatenate(lines)
    centre = np.round((every.min(axis=0) + every.max(axis=0)) / 2)
    return S.polylines_to_stroke3(lines, origin=(float(centre[0]), float(centre[1])))


def make_doodles(n: int, rng: np.random.Generator, classes: Sequence[str] | None = None) -> Doodles:
    """``n`` random doodles (stroke-3, pixels) drawn evenly from ``classes`` (default all)."""
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    names = tuple(CLASSES) if classes is None else tuple(classes)
    unknown = [c for c in names if c not in CLASSES]
    if unknown or not names:
        raise ValueError(
            f"unknown doodle class(es) {unknown or names!r}; choose from {', '.join(CLASSES)}"
        )
    labels = rng.integers(0, len(names), size=n)
    sketches = [_to_pixels(CLASSES[names[k]](rng), rng) for k in labels]
    index = {name: i for i, name in enumerate(CLASSES)}
    return Doodles(
        sketches, np.array([index[names[k]] for k in labels], dtype=np.int64), tuple(CLASSES)
    )


def doodle_dataset(n_train: int, n_valid: int, n_test: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Train/valid/test splits shaped like a sketch-rnn ``.npz`` file, from ``seed``.

    Keys ``train``/``valid``/``test`` hold object arrays of int16 ``(N, 3)`` stroke-3
    arrays; ``<split>_labels`` their class indices into ``classes``.
    """
    out: dict[str, np.ndarray] = {}
    root = np.random.default_rng(seed)
    for split, n, child in zip(
        ("train", "valid", "test"), (n_train, n_valid, n_test), root.spawn(3), strict=True
    ):
        d = make_doodles(n, child)
        arr = np.empty(n, dtype=object)
        for i, s in enumerate(d.sketches):
            arr[i] = s.astype(np.int16)
        out[split] = arr
        out[f"{split}_labels"] = d.labels
    out["classes"] = np.array(list(CLASSES))
    return out
