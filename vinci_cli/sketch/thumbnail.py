"""Small greyscale rasters of sketches, the input of the recogniser.

A sketch (stroke-3, pixels) is fitted into a ``size``×``size`` square: its bounding box is
scaled uniformly (the aspect ratio kept) so that its longer side spans ``size − 2·margin``
pixels, and centred. Lines are drawn ``line_width`` pixels wide at ``supersample``× the size
with Pillow, then box-downsampled (the mean of each ``supersample``² block), which
anti-aliases them. The result is ``float32`` in ``[0, 1]``, ink = 1 on a 0 background.

Everything here is a pure function of its arguments: the same sketch gives the same raster.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from PIL import Image, ImageDraw

from vinci_cli.sketch.strokes import as_stroke3, quickdraw_lines, stroke3_to_polylines

FloatArray = NDArray[np.float32]
STYLES = ("none", "quickdraw")
"""The input styles of :class:`RasterSpec`."""


@dataclass(frozen=True)
class RasterSpec:
    """How a sketch becomes a raster."""

    size: int = 64
    """Side of the square raster in pixels."""
    margin: float = 3.0
    """Blank pixels kept between the bounding box and each edge."""
    line_width: float = 2.0
    """Width of the drawn lines in raster pixels."""
    supersample: int = 2
    """Drawn at this many times the size, then box-downsampled (anti-aliasing)."""
    style: str = "none"
    """``"quickdraw"``: every sketch is first put in Quick, Draw!'s simplified style
    (:func:`vinci_cli.sketch.strokes.quickdraw_lines`: 255 px, integer points, RDP ε = 2), so
    sketches of any source and scale reach the raster alike; ``"none"``: drawn as given."""

    def __post_init__(self) -> None:
        if self.style not in STYLES:
            raise ValueError(f"style must be one of {', '.join(STYLES)}, got {self.style!r}")
        if self.size < 8:
            raise ValueError(f"size must be >= 8, got {self.size}")
        if not 0 <= self.margin < self.size / 2 - 1:
            raise ValueError(f"margin must be in [0, {self.size / 2 - 1}), got {self.margin}")
        if self.line_width <= 0:
            raise ValueError(f"line_width must be > 0, got {self.line_width}")
        if self.supersample < 1:
            raise ValueError(f"supersample must be >= 1, got {self.supersample}")


def fit_polylines(
    polylines: Sequence[ArrayLike], size: float, margin: float
) -> list[NDArray[np.float64]]:
    """Polylines moved and scaled uniformly so their joint bounding box fits centred in a
    ``size``×``size`` square with ``margin`` on the tighter axis (a single point or a
    zero-size box lands in the centre)."""
    runs = [np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in polylines]
    runs = [r for r in runs if len(r)]
    if not runs:
        return []
    pts = np.concatenate(runs)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    extent = float(np.max(hi - lo))
    scale = (size - 2 * margin) / extent if extent > 0 else 0.0
    centre = (lo + hi) / 2
    return [(r - centre) * scale + size / 2 for r in runs]


ORDER_LAST = 0.25
"""With ``by_order``, the ink of the last stroke (the first is 1)."""


def rasterise_polylines(
    polylines: Sequence[ArrayLike], spec: RasterSpec | None = None, by_order: bool = False
) -> FloatArray:
    """The ``(size, size)`` float32 raster of absolute polylines (ink 1, background 0).

    ``by_order``: stroke ``k`` of ``n`` is drawn with ink ``1 − (1 − ORDER_LAST)·k/(n − 1)``,
    later strokes over earlier ones, so the raster says in what order the strokes came."""
    return rasterise_channels(polylines, spec, (by_order,))[0]


def rasterise_channels(
    polylines: Sequence[ArrayLike], spec: RasterSpec | None = None,
    by_order: Sequence[bool] = (False,),
) -> FloatArray:
    """``(len(by_order), size, size)`` rasters of the same polylines, fitted once: channel
    ``i`` inked by stroke order when ``by_order[i]`` (:func:`rasterise_polylines`)."""
    spec = spec or RasterSpec()
    k = spec.supersample
    big = spec.size * k
    canvases = [Image.new("L", (big, big), 0) for _ in by_order]
    if spec.style == "quickdraw":
        polylines = quickdraw_lines(polylines)
    lines = fit_polylines(polylines, big, spec.margin * k)
    if lines:
        width = max(1, round(spec.line_width * k))
        r = width / 2
        last = max(1, len(lines) - 1)
        points = [[(float(x), float(y)) for x, y in line] for line in lines]  # once, all channels
        for canvas, order in zip(canvases, by_order, strict=True):
            draw = ImageDraw.Draw(canvas)
            for j, pts in enumerate(points):
                ink = round(255 * (1 - (1 - ORDER_LAST) * j / last)) if order else 255
                if len(pts) > 1:
                    draw.line(pts, fill=ink, width=width, joint="curve")
                for x, y in (pts[0], pts[-1]):  # round caps (and a dot for a single point)
                    draw.ellipse((x - r, y - r, x + r, y + r), fill=ink)
    img = np.stack([np.asarray(c, dtype=np.float32) for c in canvases]) / 255.0
    if k > 1:
        img = img.reshape(len(canvases), spec.size, k, spec.size, k).mean(axis=(2, 4))
    return img.astype(np.float32)


def rasterise(strokes: ArrayLike, spec: RasterSpec | None = None,
              by_order: bool = False) -> FloatArray:
    """The ``(size, size)`` float32 raster of one stroke-3 sketch (ink 1, background 0;
    ``by_order`` as in :func:`rasterise_polylines`)."""
    s3 = as_stroke3(strokes)
    return rasterise_polylines(stroke3_to_polylines(s3) if len(s3) else [], spec, by_order)


def rasterise_many(
    sketches: Sequence[ArrayLike], spec: RasterSpec | None = None
) -> FloatArray:
    """``(n, size, size)`` rasters of ``sketches``."""
    spec = spec or RasterSpec()
    out = np.zeros((len(sketches), spec.size, spec.size), dtype=np.float32)
    for i, s in enumerate(sketches):
        out[i] = rasterise(s, spec)
    return out
