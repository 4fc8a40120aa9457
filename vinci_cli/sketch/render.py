"""Pictures of sketches: SVG (svgwrite), PNG and animated GIF (pillow), and grids of them.

Every renderer takes stroke-3 in pixels (``y`` grows down) and fits the drawing's bounding
box into its canvas (a square of ``style.size`` pixels for PNG/GIF cells; the drawing's own
aspect ratio for a single SVG), leaving ``style.border`` pixels of blank margin. The first
``n_seed`` rows of a :class:`~vinci_cli.sketch.formats.SketchRecord` are the seed and are drawn in
``style.seed_color``; the continuation in ``style.color`` (``plain=True`` draws everything in
``color`` on ``background``).

:func:`write_sketches` picks the format from the suffix of the output path (``.svg``,
``.png``, ``.gif``, ``.json``; ``.gcode``/``.hpgl`` for pen plotters, one sketch each,
:mod:`vinci_cli.sketch.plotter`); several records make a grid (GIF: every cell animates at
once, one frame per stroke step of the longest sketch; JSON: a list). Every file is written
atomically.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import svgwrite
from PIL import Image, ImageColor, ImageDraw, ImageFont

from vinci_cli import fileio, limits
from vinci_cli.errors import InputError
from vinci_cli.sketch.formats import SketchRecord, write_sketches_json
from vinci_cli.sketch.plotter import PLOTTER_SUFFIXES, PlotStyle, render_plot
from vinci_cli.sketch.strokes import BBox, as_stroke3, bbox, points_bbox, to_absolute

OUTPUT_SUFFIXES = (".svg", ".png", ".gif", ".json", *PLOTTER_SUFFIXES)
"""The output formats :func:`write_sketches` knows, by file suffix."""


@dataclass(frozen=True)
class RenderStyle:
    """How sketches are drawn (every renderer and the CLI share it)."""

    size: int = 256
    """Side of one PNG/GIF cell in pixels (the nominal width of an SVG cell)."""
    border: int = 20
    """Blank margin between the drawing and the cell edge, in output pixels."""
    line_width: float = 2.5
    """Width of the lines in output pixels."""
    color: str = "#111111"
    """Colour of the drawing (the continuation, when there is a seed)."""
    seed_color: str = "#d62728"
    """Colour of the seed rows (the first ``n_seed`` rows)."""
    background: str = "#ffffff"
    """Canvas colour (PNG/GIF; SVG gets a background rectangle)."""
    plain: bool = False
    """Black on white, the seed in the same colour as the rest (ignores the colours above)."""
    dots: bool = False
    """Draw a one-point pen run as a dot. In stroke-3 it is a pen-up move that draws nothing,
    which is how sketch-rnn and the environment's canvas treat it, so it is off by default;
    turn it on for data whose one-point strokes are taps (raw Quick, Draw! strokes)."""
    antialias: bool = True
    """PNG/GIF: draw at 4x and downsample (smooth lines); False gives hard-edged pixels."""
    columns: int | None = None
    """Grid columns (None: the smallest square grid that holds every sketch)."""
    captions: tuple[str, ...] | None = None
    """Grid captions, one per sketch, written under each cell (None: no captions)."""
    frame_ms: int = 120
    """GIF: milliseconds per frame."""
    hold_ms: int = 1500
    """GIF: how long the finished drawing stays before the loop restarts."""
    rows_per_frame: int | None = None
    """GIF: rows of stroke-3 added per frame (None: one frame per pen-down stroke)."""

    def __post_init__(self) -> None:
        if self.size < 16:
            raise InputError(f"image size must be at least 16 pixels, got {self.size}")
        if not 0 <= self.border < self.size // 2 - 2:
            raise InputError(f"border must be in [0, {self.size // 2 - 2}), got {self.border}")
        if not self.line_width > 0:
            raise InputError(f"line width must be positive, got {self.line_width}")
        if self.columns is not None and self.columns < 1:
            raise InputError(f"columns must be at least 1, got {self.columns}")
        if self.rows_per_frame is not None and self.rows_per_frame < 1:
            raise InputError(f"rows per frame must be at least 1, got {self.rows_per_frame}")
        if self.frame_ms < 1 or self.hold_ms < 1:
            raise InputError("GIF frame durations must be positive milliseconds")
        for name in ("color", "seed_color", "background"):
            try:
                ImageColor.getrgb(getattr(self, name))
            except ValueError:
                raise InputError(
                    f"{name.replace('_', ' ')} {getattr(self, name)!r} is not a colour"
                ) from None

    @property
    def ink(self) -> str:
        return "#000000" if self.plain else self.color

    @property
    def seed_ink(self) -> str:
        return "#000000" if self.plain else self.seed_color

    @property
    def paper(self) -> str:
        return "#ffffff" if self.plain else self.background


def make_style(**options: Any) -> RenderStyle:
    """A :class:`RenderStyle` from keyword options; ``None`` values keep the default."""
    known = {f.name for f in fields(RenderStyle)}
    unknown = sorted(set(options) - known)
    if unknown:
        raise InputError(f"unknown render option(s) {', '.join(unknown)}; known: "
                         f"{', '.join(sorted(known))}")
    given = {k: v for k, v in options.items() if v is not None}
    if "captions" in given:
        given["captions"] = tuple(str(c) for c in given["captions"])
    return RenderStyle(**given)


class Run(NamedTuple):
    """One pen-down run of absolute points, and whether it belongs to the seed."""

    points: np.ndarray
    seed: bool


def pen_runs(strokes: Any, n_seed: int = 0) -> list[Run]:
    """Split a stroke-3 sketch into pen-down runs, cut where the seed rows end.

    The line into point ``i`` is drawn by row ``i`` (when row ``i - 1`` left the pen down)
    and belongs to the seed iff ``i < n_seed``; a run that crosses the seed's end is cut in
    two that share the point. A run of one point (a dot) is kept.
    """
    s3 = as_stroke3(strokes)
    pts = to_absolute(s3).astype(np.float64)
    runs: list[Run] = []
    start, flag = 0, None  # flag: seed-ness of the current run's lines (None: no line yet)
    for i in range(1, len(s3)):
        if s3[i - 1, 2] > 0.5:
            runs.append(Run(pts[start:i], start < n_seed if flag is None else flag))
            start, flag = i, None
            continue
        seg_seed = i < n_seed
        if flag is not None and seg_seed != flag:
            runs.append(Run(pts[start:i], flag))
            start = i - 1
        flag = seg_seed
    if len(s3):
        runs.append(Run(pts[start:], start < n_seed if flag is None else flag))
    return runs


def drawn_runs(strokes: Any, n_seed: int, style: RenderStyle) -> list[Run]:
    """The runs a renderer draws: :func:`pen_runs` without one-point runs unless ``dots``."""
    return [r for r in pen_runs(strokes, n_seed) if style.dots or len(r.points) > 1]


def ink_bbox(strokes: Any, style: RenderStyle) -> BBox:
    """Bounding box of what is drawn (every point when nothing is), so that pen-up moves
    that draw nothing do not shrink the drawing inside its frame."""
    s3 = as_stroke3(strokes)
    runs = drawn_runs(s3, 0, style)
    if not runs:
        return bbox(s3)
    return points_bbox(np.concatenate([r.points for r in runs]))


def sketch_of(record: SketchRecord | Any) -> SketchRecord:
    """Accept a :class:`SketchRecord` or a bare stroke-3 array."""
    return record if isinstance(record, SketchRecord) else SketchRecord(as_stroke3(record))


class _Fit(NamedTuple):
    """Affine map sketch → canvas: ``canvas = (p - origin) * scale + offset``."""

    origin: np.ndarray
    scale: float
    offset: np.ndarray

    def apply(self, pts: np.ndarray) -> np.ndarray:
        return (pts - self.origin) * self.scale + self.offset


def _fit(strokes: np.ndarray, width: float, height: float, border: float,
         style: RenderStyle) -> _Fit:
    """Scale and centre the drawing's bbox into a ``width`` × ``height`` box minus ``border``."""
    box = ink_bbox(strokes, style)
    span = max(box.width, box.height)
    avail = min(width, height) - 2 * border
    scale = avail / span if span > 0 else 1.0
    centre = np.array([(box.min_x + box.max_x) / 2, (box.min_y + box.max_y) / 2])
    return _Fit(centre, scale, np.array([width / 2, height / 2]))


# ----------------------------------------------------------------------------------------- SVG


def _svg_path(dwg: svgwrite.Drawing, pts: np.ndarray, color: str, width: float) -> Any:
    head = f"M{pts[0, 0]:.2f},{pts[0, 1]:.2f}"
    # A one-point run is a dot: a zero-length line with round caps.
    tail = " ".join(f"L{x:.2f},{y:.2f}" for x, y in pts[1:]) if len(pts) > 1 else "l0,0"
    return dwg.path(
        d=f"{head} {tail}",
        fill="none",
        stroke=color,
        stroke_width=f"{width:.3f}",
        stroke_linecap="round",
        stroke_linejoin="round",
    )


def _svg_runs(dwg: svgwrite.Drawing, rec: SketchRecord, fit: _Fit | None, style: RenderStyle,
              width: float) -> None:
    for run in drawn_runs(rec.strokes, rec.n_seed, style):
        pts = run.points if fit is None else fit.apply(run.points)
        color = style.seed_ink if run.seed else style.ink
        dwg.add(_svg_path(dwg, pts, color, width))


def render_svg(record: SketchRecord | Any, style: RenderStyle | None = None) -> str:
    """One sketch as SVG text: a ``<path>`` per pen-down run, in the sketch's own pixels.

    The viewBox is the bounding box plus a margin of ``style.border`` output pixels; the
    ``width``/``height`` attributes make the larger side ``style.size`` pixels.
    """
    style = style or RenderStyle()
    rec = sketch_of(record)
    box = ink_bbox(rec.strokes, style)
    span = max(box.width, box.height, 1e-6)
    units_per_px = span / (style.size - 2 * style.border)
    margin = style.border * units_per_px
    vb_w, vb_h = box.width + 2 * margin, box.height + 2 * margin
    px_w, px_h = vb_w / units_per_px, vb_h / units_per_px
    dwg = svgwrite.Drawing(size=(f"{px_w:.1f}", f"{px_h:.1f}"), profile="full")
    dwg.viewbox(box.min_x - margin, box.min_y - margin, vb_w, vb_h)
    dwg.add(dwg.rect(insert=(box.min_x - margin, box.min_y - margin), size=(vb_w, vb_h),
                     fill=style.paper))
    _svg_runs(dwg, rec, None, style, style.line_width * units_per_px)
    return dwg.tostring()


def _grid_shape(n: int, style: RenderStyle) -> tuple[int, int]:
    cols = style.columns or max(1, math.ceil(math.sqrt(n)))
    cols = min(cols, max(n, 1))
    return cols, max(1, math.ceil(n / cols))


def _caption_height(style: RenderStyle) -> int:
    return max(12, style.size // 10) if style.captions else 0


def picture_size(n: int, style: RenderStyle) -> tuple[int, int]:
    """Width and height in pixels of the picture of ``n`` sketches (a grid when ``n > 1``)."""
    cols, rows = _grid_shape(n, style) if n > 1 else (1, 1)
    return cols * style.size, rows * (style.size + _caption_height(style))


def check_picture(n: int, style: RenderStyle, where: str, frames: int = 1) -> None:
    """Refuse a picture (and an animation of ``frames`` frames) over the pixel limits, before
    anything is allocated; ``where`` names the options or file in the one-line error."""
    w, h = picture_size(n, style)
    limits.check("picture_pixels", w * h, where, InputError, f"pixels ({w}x{h})")
    limits.check("gif_pixels", w * h * frames, where, InputError,
                 f"pixels in {frames:,} frames of {w}x{h}")


def render_svg_grid(records: Sequence[SketchRecord | Any], style: RenderStyle | None = None
                    ) -> str:
    """Many sketches in one SVG, each fitted into its own ``style.size`` square cell."""
    style = style or RenderStyle()
    recs = [sketch_of(r) for r in records]
    check_picture(len(recs), style, "SVG grid")
    cols, rows = _grid_shape(len(recs), style)
    cap = _caption_height(style)
    cw, ch = style.size, style.size + cap
    dwg = svgwrite.Drawing(size=(cols * cw, rows * ch), profile="full")
    dwg.viewbox(0, 0, cols * cw, rows * ch)
    dwg.add(dwg.rect(insert=(0, 0), size=(cols * cw, rows * ch), fill=style.paper))
    for k, rec in enumerate(recs):
        r, c = divmod(k, cols)
        fit = _fit(rec.strokes, style.size, style.size, style.border, style)
        fit = fit._replace(offset=fit.offset + np.array([c * cw, r * ch]))
        _svg_runs(dwg, rec, fit, style, style.line_width)
        if style.captions and k < len(style.captions):
            dwg.add(dwg.text(style.captions[k], insert=(c * cw + cw / 2, r * ch + style.size
                                                        + cap * 0.6),
                             text_anchor="middle", font_size=cap * 0.75,
                             font_family="sans-serif", fill=style.ink))
    return dwg.tostring()


# ------------------------------------------------------------------------------------ raster


def _draw_runs(draw: ImageDraw.ImageDraw, rec: SketchRecord, fit: _Fit, style: RenderStyle,
               k: int, rows: int | None = None) -> None:
    """Draw ``rec`` (its first ``rows`` rows) at supersampling factor ``k``."""
    strokes = rec.strokes if rows is None else rec.strokes[:rows]
    width = max(1, round(style.line_width * k))
    rad = (width - 1) / 2  # pillow bboxes are inclusive: this gives a cap exactly `width` wide
    for run in drawn_runs(strokes, rec.n_seed, style):
        pts = fit.apply(run.points) * k
        color = style.seed_ink if run.seed else style.ink
        flat = [(float(x), float(y)) for x, y in pts]
        if len(flat) > 1:
            draw.line(flat, fill=color, width=width, joint="curve")
        if width > 2:
            # Round caps (and the dot of a one-point run).
            for x, y in (flat[0], flat[-1]):
                draw.ellipse((x - rad, y - rad, x + rad, y + rad), fill=color)
        elif len(flat) == 1:
            draw.point(flat, fill=color)


def _font(px: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    try:
        return ImageFont.load_default(size=px)
    except (TypeError, OSError):  # pillow without FreeType: the fixed bitmap font
        return ImageFont.load_default()


def _raster(recs: Sequence[SketchRecord], style: RenderStyle,
            rows: Sequence[int | None] | None = None, grid: bool = True) -> Image.Image:
    """An RGB image of one sketch, or a grid of several, optionally truncated per sketch."""
    k = 4 if style.antialias else 1
    cols, nrows = _grid_shape(len(recs), style) if grid else (1, 1)
    cap = _caption_height(style)
    cw, ch = style.size, style.size + cap
    check_picture(len(recs) if grid else 1, style, "picture")
    img = Image.new("RGB", (cols * cw * k, nrows * ch * k), style.paper)
    draw = ImageDraw.Draw(img)
    for i, rec in enumerate(recs):
        r, c = divmod(i, cols)
        fit = _fit(rec.strokes, style.size, style.size, style.border, style)
        fit = fit._replace(offset=fit.offset + np.array([c * cw, r * ch]))
        _draw_runs(draw, rec, fit, style, k, None if rows is None else rows[i])
    if k > 1:
        # An exact k×k box average: as smooth as LANCZOS here and ~15x faster.
        img = img.reduce(k)
    if style.captions:
        draw = ImageDraw.Draw(img)
        font = _font(int(cap * 0.75))
        for i, text in enumerate(style.captions[: len(recs)]):
            r, c = divmod(i, cols)
            draw.text((c * cw + cw / 2, r * ch + style.size + cap * 0.5), text,
                      fill=style.ink, font=font, anchor="mm")
    return img


def render_png(record: SketchRecord | Any, style: RenderStyle | None = None) -> Image.Image:
    """One sketch as a ``style.size`` square RGB image (a pillow ``Image``)."""
    return _raster([sketch_of(record)], style or RenderStyle(), grid=False)


def render_grid(records: Sequence[SketchRecord | Any], style: RenderStyle | None = None
                ) -> Image.Image:
    """Many sketches as one RGB image, each fitted into its own cell, captions optional."""
    return _raster([sketch_of(r) for r in records], style or RenderStyle())


def _frame_cuts(strokes: np.ndarray, rows_per_frame: int | None) -> list[int]:
    """Row counts after which a frame is taken: each stroke's end, or every N rows."""
    n = len(strokes)
    if n == 0:
        return [0]
    if rows_per_frame is None:
        cuts = [int(i) + 1 for i in np.flatnonzero(strokes[:, 2] > 0.5)]
        if not cuts or cuts[-1] != n:
            cuts.append(n)
        return cuts
    return [*range(rows_per_frame, n, rows_per_frame), n]


def gif_frames(records: Sequence[SketchRecord | Any], style: RenderStyle | None = None
               ) -> list[Image.Image]:
    """The frames of the drawing-order animation (one cell per sketch, all drawn at once).

    Frame ``j`` shows each sketch up to its ``j``-th cut (the end of its ``j``-th stroke, or
    ``j * rows_per_frame`` rows); sketches that are finished stay complete. Frames that add
    no ink (e.g. only pen-up moves) are dropped, so each frame differs from the one before.
    """
    style = style or RenderStyle()
    recs = [sketch_of(r) for r in records]
    cuts = [_frame_cuts(r.strokes, style.rows_per_frame) for r in recs]
    check_picture(len(recs), style, "GIF", max(len(c) for c in cuts))
    frames: list[Image.Image] = []
    for j in range(max(len(c) for c in cuts)):
        rows = [c[min(j, len(c) - 1)] for c in cuts]
        img = _raster(recs, style, rows, grid=len(recs) > 1)
        if frames and img.tobytes() == frames[-1].tobytes():
            continue
        frames.append(img)
    return frames


def render_gif(records: Sequence[SketchRecord | Any], style: RenderStyle | None = None) -> bytes:
    """An animated GIF (bytes) of the drawing order; it loops forever."""
    style = style or RenderStyle()
    frames = gif_frames(records, style)
    durations = [style.frame_ms] * (len(frames) - 1) + [style.hold_ms]
    buf = io.BytesIO()
    pal = [f.convert("P", palette=Image.Palette.ADAPTIVE, colors=64) for f in frames]
    pal[0].save(buf, format="GIF", save_all=True, append_images=pal[1:], duration=durations,
                loop=0, disposal=1, optimize=False)
    return buf.getvalue()


# ---------------------------------------------------------------------------------- dispatch


def check_output_path(path: str | Path) -> Path:
    """Return ``path`` if its suffix is an output format, else raise :class:`InputError`.

    Call it before any work so that a wrong ``-o`` fails at once.
    """
    p = Path(path)
    if p.suffix.lower() not in OUTPUT_SUFFIXES:
        raise InputError(
            f"output {str(p)!r}: unknown format {p.suffix or '(no suffix)'!r}; "
            f"use one of {', '.join(OUTPUT_SUFFIXES)}"
        )
    if p.exists() and p.is_dir():
        raise InputError(f"output {str(p)!r} is a directory")
    return p


def _png_bytes(img: Image.Image) -> bytes:
    buf = io.BytesIO()
    img.save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def write_sketches(path: str | Path,
                   records: Sequence[SketchRecord | Any] | SketchRecord | np.ndarray,
                   plot_style: PlotStyle | None = None, **style: Any) -> Path:
    """Write sketches to ``path`` in the format of its suffix (atomically); return the path.

    ``style`` holds :class:`RenderStyle` fields (``None`` keeps a default). One record gives
    a single picture; several a grid (SVG/PNG), a grid animation (GIF) or a list (JSON).
    ``plot_style`` places a ``.gcode``/``.hpgl`` drawing on paper (default A4, ``z`` pen).
    """
    p = check_output_path(path)
    if isinstance(records, SketchRecord) or (isinstance(records, np.ndarray)
                                             and records.ndim == 2):
        records = [records]  # one sketch, not a sequence of them
    recs = [sketch_of(r) for r in records]
    if not recs:
        raise InputError(f"output {str(p)!r}: no sketches to write")
    suffix = p.suffix.lower()
    if suffix in PLOTTER_SUFFIXES:
        if style and any(v is not None for v in style.values()):
            make_style(**style)  # still reject unknown options
        if len(recs) != 1:
            raise InputError(f"output {str(p)!r}: a plotter file holds one drawing, got "
                             f"{len(recs)} (use -n 1)")
        return fileio.write_text(p, render_plot(suffix, recs[0].strokes, plot_style, p.name))
    if suffix == ".json":
        if style and any(v is not None for v in style.values()):
            make_style(**style)  # still reject unknown options
        return write_sketches_json(p, recs)
    st = make_style(**style)
    frames = 1
    if suffix == ".gif":
        frames = max(len(_frame_cuts(r.strokes, st.rows_per_frame)) for r in recs)
    check_picture(len(recs), st, f"output {str(p)!r}", frames)
    if suffix == ".svg":
        text = render_svg(recs[0], st) if len(recs) == 1 else render_svg_grid(recs, st)
        return fileio.write_text(p, text)
    if suffix == ".png":
        img = render_png(recs[0], st) if len(recs) == 1 else render_grid(recs, st)
        return fileio.write_bytes(p, _png_bytes(img))
    assert suffix == ".gif"
    return fileio.write_bytes(p, render_gif(recs, st))


__all__ = [
    "OUTPUT_SUFFIXES",
    "RenderStyle",
    "Run",
    "check_output_path",
    "check_picture",
    "gif_frames",
    "make_style",
    "pen_runs",
    "picture_size",
    "render_gif",
    "render_grid",
    "render_png",
    "render_svg",
    "render_svg_grid",
    "write_sketches",
]
