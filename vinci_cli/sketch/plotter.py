"""Pen-plotter output: G-code (GRBL dialect) and HPGL of one stroke-3 sketch.

    polylines (pen-down runs) → order (nearest neighbour, runs may be reversed) → fit into
    the paper's drawable area (margins, aspect kept, centred, y flipped) → G-code or HPGL

Machine coordinates are millimetres with the origin at the paper's bottom-left corner and
``y`` growing up (the sketch's ``y`` grows down, so it is flipped: the drawing comes out
upright). The pen is lifted and lowered by a :class:`PenProfile`: a Z axis (``G0 Z5`` /
``G1 Z0``) or a servo on the spindle output (``M3 S…`` / ``M5`` followed by a ``G4`` dwell),
as GRBL pen plotters do. docs/studio.md documents the dialect.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vinci_cli.errors import InputError
from vinci_cli.sketch.strokes import as_stroke3, stroke3_to_polylines

PLOTTER_SUFFIXES = (".gcode", ".hpgl")
"""The plotter formats :func:`plot` writes, by file suffix."""

PAPERS: dict[str, tuple[float, float]] = {
    "A3": (297.0, 420.0),
    "A4": (210.0, 297.0),
    "A5": (148.0, 210.0),
    "A6": (105.0, 148.0),
    "LETTER": (215.9, 279.4),
}
"""Portrait paper sizes in millimetres (width, height)."""

HPGL_UNITS_PER_MM = 40
"""HPGL plotter units: 0.025 mm each."""

_WXH = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*[xX×]\s*(\d+(?:\.\d+)?)\s*(?:mm)?\s*$")


@dataclass(frozen=True)
class Paper:
    """A sheet in millimetres."""

    width: float
    height: float
    name: str = ""

    def __post_init__(self) -> None:
        for what, v in (("width", self.width), ("height", self.height)):
            if not (math.isfinite(v) and 20 <= v <= 2000):
                raise InputError(f"paper {what} must be in [20, 2000] mm, got {v:g}")


def parse_paper(text: str) -> Paper:
    """``A4``, ``A5``, ``A4-landscape``, ``letter`` or ``WxHmm`` (``200x150mm``) → Paper."""
    raw = text.strip()
    name, _, orient = raw.upper().partition("-")
    if name in PAPERS and orient in ("", "PORTRAIT", "LANDSCAPE"):
        w, h = PAPERS[name]
        if orient == "LANDSCAPE":
            w, h = h, w
        return Paper(w, h, raw)
    m = _WXH.match(raw)
    if m is None:
        raise InputError(f"--paper {text!r}: use {', '.join(PAPERS)} (optionally "
                         "-landscape) or WxHmm such as 200x150mm")
    return Paper(float(m.group(1)), float(m.group(2)), raw)


@dataclass(frozen=True)
class PenProfile:
    """How the plotter lifts and lowers its pen, and how fast it moves."""

    kind: str = "z"
    """``z``: a Z axis (``G0 Z{z_up}`` / ``G1 Z{z_down}``); ``servo``: ``servo_down`` /
    ``servo_up`` commands (GRBL's spindle PWM driving a servo), each followed by a dwell."""
    z_up: float = 5.0
    """Z height of the lifted pen (mm)."""
    z_down: float = 0.0
    """Z height of the pen on the paper (mm)."""
    z_feed: float = 600.0
    """Feed rate of the pen going down (mm/min; ``z`` only; lifting uses ``G0``)."""
    servo_down: str = "M3 S1000"
    """Command that lowers a servo pen."""
    servo_up: str = "M5"
    """Command that lifts a servo pen."""
    dwell_s: float = 0.15
    """Seconds to wait after a servo moves (``G4 P…``; GRBL reads P in seconds)."""
    draw_feed: float = 1500.0
    """Feed rate while drawing (mm/min, ``G1 … F``); travel moves use ``G0`` (rapid)."""

    def __post_init__(self) -> None:
        if self.kind not in ("z", "servo"):
            raise InputError(f"pen profile must be 'z' or 'servo', got {self.kind!r}")
        for what, v in (("z_feed", self.z_feed), ("draw_feed", self.draw_feed)):
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"pen profile {what} must be > 0, got {v:g}")
        if not (math.isfinite(self.dwell_s) and 0 <= self.dwell_s <= 10):
            raise InputError(f"pen profile dwell_s must be in [0, 10] s, got {self.dwell_s:g}")
        if self.kind == "z" and not self.z_up > self.z_down:
            raise InputError(f"pen profile z_up ({self.z_up:g}) must be above z_down "
                             f"({self.z_down:g})")

    def up(self) -> list[str]:
        if self.kind == "z":
            return [f"G0 Z{_f(self.z_up)}"]
        return [self.servo_up, f"G4 P{_f(self.dwell_s)}"]

    def down(self) -> list[str]:
        if self.kind == "z":
            return [f"G1 Z{_f(self.z_down)} F{_f(self.z_feed)}"]
        return [self.servo_down, f"G4 P{_f(self.dwell_s)}"]


@dataclass(frozen=True)
class PlotStyle:
    """Where on the paper the drawing goes and how the pen moves."""

    paper: Paper = field(default_factory=lambda: Paper(*PAPERS["A4"], "A4"))
    margin: float = 15.0
    """Blank margin on every side (mm)."""
    pen: PenProfile = field(default_factory=PenProfile)
    order: bool = True
    """Reorder (and reverse) strokes to shorten pen-up travel; False keeps the drawing order."""

    def __post_init__(self) -> None:
        short = min(self.paper.width, self.paper.height)
        if not (math.isfinite(self.margin) and 0 <= self.margin < short / 2 - 5):
            raise InputError(f"--margin must be in [0, {short / 2 - 5:g}) mm for this paper, "
                             f"got {self.margin:g}")


def make_plot_style(paper: str | Paper | None = None, margin: float | None = None,
                    pen: str | PenProfile | None = None, **pen_fields: Any) -> PlotStyle:
    """A :class:`PlotStyle` from CLI-ish values (``None`` keeps a default)."""
    kw: dict[str, Any] = {}
    if paper is not None:
        kw["paper"] = parse_paper(paper) if isinstance(paper, str) else paper
    if margin is not None:
        kw["margin"] = float(margin)
    if isinstance(pen, PenProfile):
        kw["pen"] = pen
    elif pen is not None or pen_fields:
        kw["pen"] = PenProfile(**({} if pen is None else {"kind": pen}),
                               **{k: v for k, v in pen_fields.items() if v is not None})
    return PlotStyle(**kw)


def _f(v: float) -> str:
    """A coordinate with at most 3 decimals and no trailing zeros (``-0`` written ``0``)."""
    text = f"{v:.3f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def drawn_polylines(strokes: Any) -> list[np.ndarray]:
    """The pen-down runs of a stroke-3 sketch that draw a line (two points or more)."""
    return [p.astype(np.float64) for p in stroke3_to_polylines(as_stroke3(strokes))
            if len(p) > 1]


def order_polylines(polylines: Sequence[np.ndarray],
                    start: tuple[float, float] = (0.0, 0.0)) -> list[np.ndarray]:
    """Greedy nearest neighbour: from ``start``, always draw next the run whose nearer end is
    closest, reversed when its far end is nearer. Ties keep the drawing order."""
    left = list(range(len(polylines)))
    heads = np.array([p[0] for p in polylines]).reshape(-1, 2)
    tails = np.array([p[-1] for p in polylines]).reshape(-1, 2)
    pos = np.asarray(start, dtype=np.float64)
    out = []
    while left:
        idx = np.asarray(left)
        d_head = np.hypot(*(heads[idx] - pos).T)
        d_tail = np.hypot(*(tails[idx] - pos).T)
        best_head, best_tail = int(np.argmin(d_head)), int(np.argmin(d_tail))
        if d_tail[best_tail] < d_head[best_head]:
            k, line = int(idx[best_tail]), polylines[int(idx[best_tail])][::-1]
        else:
            k, line = int(idx[best_head]), polylines[int(idx[best_head])]
        out.append(line)
        pos = line[-1]
        left.remove(k)
    return out


def travel_length(polylines: Sequence[np.ndarray],
                  start: tuple[float, float] = (0.0, 0.0)) -> float:
    """Pen-up distance from ``start`` through the runs in this order and back to ``start``."""
    pos = np.asarray(start, dtype=np.float64)
    total = 0.0
    for p in polylines:
        total += float(np.hypot(*(p[0] - pos)))
        pos = p[-1]
    return total + float(np.hypot(*(pos - np.asarray(start))))


def fit_to_paper(polylines: Sequence[np.ndarray], style: PlotStyle) -> list[np.ndarray]:
    """The runs in paper millimetres: scaled (aspect kept) into the area inside the margins,
    centred, ``y`` flipped so that the origin is the bottom-left corner."""
    if not polylines:
        return []
    pts = np.concatenate(polylines)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = np.maximum(hi - lo, 1e-9)
    area = np.array([style.paper.width, style.paper.height]) - 2 * style.margin
    scale = float(np.min(area / span))
    size = (hi - lo) * scale
    offset = style.margin + (area - size) / 2
    out = []
    for p in polylines:
        q = (p - lo) * scale
        x = offset[0] + q[:, 0]
        y = style.paper.height - (offset[1] + q[:, 1])
        out.append(np.stack([x, y], axis=1))
    return out


def plot_polylines(strokes: Any, style: PlotStyle) -> list[np.ndarray]:
    """The runs of ``strokes`` as they will be plotted: in paper mm, in plotting order."""
    lines = fit_to_paper(drawn_polylines(strokes), style)
    return order_polylines(lines) if style.order else lines


def render_gcode(strokes: Any, style: PlotStyle | None = None, title: str = "") -> str:
    """G-code (GRBL dialect: G21 mm, G90 absolute, G0 travel, G1 draw, M2 end)."""
    style = style or PlotStyle()
    lines = plot_polylines(strokes, style)
    p = style.paper
    out = [f"; vinci G-code (GRBL) {title}".rstrip(),
           f"; paper {p.name or 'custom'} {_f(p.width)} x {_f(p.height)} mm, margin "
           f"{_f(style.margin)} mm, pen {style.pen.kind}, {len(lines)} strokes",
           "G21", "G90", "G17", *style.pen.up()]
    for line in lines:
        out.append(f"G0 X{_f(line[0, 0])} Y{_f(line[0, 1])}")
        out += style.pen.down()
        out.append(f"G1 X{_f(line[1, 0])} Y{_f(line[1, 1])} F{_f(style.pen.draw_feed)}")
        out += [f"G1 X{_f(x)} Y{_f(y)}" for x, y in line[2:]]
        out += style.pen.up()
    out += ["G0 X0 Y0", "M2"]
    return "\n".join(out) + "\n"


def render_hpgl(strokes: Any, style: PlotStyle | None = None) -> str:
    """HPGL: ``IN`` then per stroke ``PU x,y;PD x,y,…;`` in plotter units (0.025 mm)."""
    style = style or PlotStyle()
    out = ["IN;", "SP1;"]
    for line in plot_polylines(strokes, style):
        u = np.rint(line * HPGL_UNITS_PER_MM).astype(np.int64)
        out.append(f"PU{u[0, 0]},{u[0, 1]};")
        out.append("PD" + ",".join(f"{x},{y}" for x, y in u[1:]) + ";")
    out += ["PU0,0;", "SP0;"]
    return "\n".join(out) + "\n"


def render_plot(suffix: str, strokes: Any, style: PlotStyle | None = None,
                title: str = "") -> str:
    """The plotter file of ``suffix`` (``.gcode`` or ``.hpgl``)."""
    if suffix == ".gcode":
        return render_gcode(strokes, style, title)
    if suffix == ".hpgl":
        return render_hpgl(strokes, style)
    raise InputError(f"unknown plotter format {suffix!r}; use {', '.join(PLOTTER_SUFFIXES)}")


__all__ = [
    "PAPERS",
    "PLOTTER_SUFFIXES",
    "Paper",
    "PenProfile",
    "PlotStyle",
    "drawn_polylines",
    "fit_to_paper",
    "make_plot_style",
    "order_polylines",
    "parse_paper",
    "plot_polylines",
    "render_gcode",
    "render_hpgl",
    "render_plot",
    "travel_length",
]
