"""The environment's incremental 1-pixel rasteriser.

A :class:`Canvas` holds the ink of one sketch on an unbounded integer pixel grid. Each
stroke-5 row adds only its own segment (a DDA/Bresenham line between the rounded end
points), so a step costs O(segment length) whatever the sketch's size; the ink bounding box
and the ink-pixel count are kept up to date on the way. The backing array grows in chunks
when the pen leaves it. Pixel ``(x, y)`` is the point rounded half-up, ``y`` pointing down
(image rows), as in Quick, Draw! data.

Pen semantics follow :mod:`vinci_cli.sketch.strokes`: the pen starts up, and row ``i`` draws the
line from the previous point to its own point iff the *previous* row left the pen down
(``p1``). A pen-down row with a zero offset marks one pixel (a dot).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vinci_cli.sketch.strokes import as_stroke5

INK = 0
WHITE = 255
PEN_DOWN, PEN_UP, PEN_END = 0, 1, 2
"""Pen states as the argmax of ``(p1, p2, p3)``."""
SHORT_SEGMENT = 48
"""Segments up to this many steps take the pure-Python path (numpy beyond)."""


class PixelBox(NamedTuple):
    """Inclusive integer bounding box of ink pixels."""

    x0: int
    y0: int
    x1: int
    y1: int

    @property
    def width(self) -> int:
        return self.x1 - self.x0 + 1

    @property
    def height(self) -> int:
        return self.y1 - self.y0 + 1

    @property
    def area(self) -> int:
        return self.width * self.height


def to_pixel(v: float) -> int:
    """Round a coordinate half-up to its pixel index (symmetric for ±, unlike banker's)."""
    return math.floor(v + 0.5)


def line_pixels(x0: int, y0: int, x1: int, y1: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """The 8-connected 1-pixel line from ``(x0, y0)`` to ``(x1, y1)``, both ends included.

    One pixel per step along the major axis, the minor coordinate rounded half-up in exact
    integer arithmetic (the pixels of Bresenham's algorithm up to tie-breaking); no pixel
    repeats, so counts over the result are exact.
    """
    dx, dy = x1 - x0, y1 - y0
    n = max(abs(dx), abs(dy))
    if n == 0:
        return np.array([x0], dtype=np.intp), np.array([y0], dtype=np.intp)
    two_i = np.arange(0, 2 * n + 1, 2, dtype=np.intp)
    xs = x0 + (two_i * dx + n) // (2 * n)
    ys = y0 + (two_i * dy + n) // (2 * n)
    return xs, ys


def brush_offsets(width: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Pixel offsets of a square ``width``×``width`` brush centred on the line."""
    if width < 1:
        raise ValueError(f"line_width must be >= 1, got {width}")
    r = np.arange(width, dtype=np.intp) - (width - 1) // 2
    ox, oy = np.meshgrid(r, r)
    return ox.ravel(), oy.ravel()


class Canvas:
    """An unbounded white canvas that a sketch is drawn onto one stroke-5 row at a time.

    State: the pen's exact (float) position, whether the last row left the pen down, the ink
    grid, the ink bbox and the ink-pixel count. ``reset()`` clears it for a new episode.
    """

    def __init__(self, line_width: int = 1, chunk: int = 256) -> None:
        if chunk < 8:
            raise ValueError(f"chunk must be >= 8, got {chunk}")
        self.line_width = int(line_width)
        self._brush = brush_offsets(self.line_width) if self.line_width > 1 else None
        self._reach = (self.line_width - 1) // 2 + 1  # brush extent beyond the line
        self.chunk = int(chunk)
        self.reset()

    # ------------------------------------------------------------------ state

    def reset(self) -> None:
        """Blank canvas, pen up at the origin."""
        half = self.chunk // 2
        self._set_grid(np.full((self.chunk, self.chunk), WHITE, dtype=np.uint8))
        self._ox = self._oy = -half  # pixel coordinate of grid[0, 0]
        self._x = self._y = 0.0
        self._px = self._py = 0
        self.pen_down = False
        self.ended = False
        self._ink = 0
        self._bbox: list[int] | None = None

    @property
    def pen(self) -> tuple[float, float]:
        """The pen's absolute position in pixels (float)."""
        return self._x, self._y

    @property
    def ink_pixels(self) -> int:
        """Number of distinct ink pixels."""
        return self._ink

    @property
    def bbox(self) -> PixelBox | None:
        """Inclusive bbox of the ink, ``None`` while nothing is drawn."""
        return None if self._bbox is None else PixelBox(*self._bbox)

    @property
    def backing_shape(self) -> tuple[int, int]:
        """Shape of the backing array (grows in chunks; for tests and benchmarks)."""
        h, w = self._grid.shape
        return int(h), int(w)

    # ------------------------------------------------------------------ drawing

    def step(self, dx: float, dy: float, pen: int) -> int:
        """Apply one stroke-5 row (pen = argmax of p1, p2, p3); return the new ink pixels.

        An end row (``pen == 2``) carries no offset: it only marks the sketch ended.
        """
        if self.ended:
            raise ValueError("the sketch has ended (p3); reset the canvas to draw again")
        if pen == PEN_END:
            self.ended = True
            self.pen_down = False
            return 0
        x, y = self._x + float(dx), self._y + float(dy)
        px, py = to_pixel(x), to_pixel(y)
        added = self._segment(self._px, self._py, px, py) if self.pen_down else 0
        self._x, self._y, self._px, self._py = x, y, px, py
        self.pen_down = pen == PEN_DOWN
        return added

    def draw(self, strokes5: ArrayLike) -> int:
        """Apply stroke-5 rows in order (stops after an end row); return the new ink pixels."""
        rows = as_stroke5(strokes5)
        pens = np.argmax(rows[:, 2:5], axis=1) if len(rows) else np.zeros(0, dtype=np.intp)
        added = 0
        for (dx, dy), pen in zip(rows[:, 0:2].tolist(), pens.tolist(), strict=True):
            added += self.step(dx, dy, pen)
            if self.ended:
                break
        return added

    def _segment(self, x0: int, y0: int, x1: int, y1: int) -> int:
        reach = self._reach
        self._ensure(
            min(x0, x1) - reach, min(y0, y1) - reach, max(x0, x1) + reach, max(y0, y1) + reach
        )
        n = max(abs(x1 - x0), abs(y1 - y0))
        if self._brush is None and n <= SHORT_SEGMENT:
            added = self._short_segment(x0, y0, x1, y1, n)
        else:
            added = self._long_segment(x0, y0, x1, y1)
        self._ink += added
        box = self._bbox
        lo_x, hi_x = (x0, x1) if x0 <= x1 else (x1, x0)
        lo_y, hi_y = (y0, y1) if y0 <= y1 else (y1, y0)
        if self._brush is not None:
            lo_x, lo_y = lo_x - (reach - 1), lo_y - (reach - 1)
            hi_x, hi_y = hi_x + self.line_width - reach, hi_y + self.line_width - reach
        if box is None:
            self._bbox = [lo_x, lo_y, hi_x, hi_y]
        else:
            box[0] = min(box[0], lo_x)
            box[1] = min(box[1], lo_y)
            box[2] = max(box[2], hi_x)
            box[3] = max(box[3], hi_y)
        return added

    def _short_segment(self, x0: int, y0: int, x1: int, y1: int, n: int) -> int:
        """Pure-Python path for the env's short steps (faster than numpy below ~50 px):
        the same pixels as :func:`line_pixels`."""
        flat, w = self._flat, self._grid.shape[1]
        base = (y0 - self._oy) * w + (x0 - self._ox)
        if n == 0:
            added = 1 if flat[base] else 0
            flat[base] = INK
            return added
        dx, dy, n2 = x1 - x0, y1 - y0, 2 * n
        added = 0
        for i in range(n + 1):
            k = base + ((2 * i * dy + n) // n2) * w + (2 * i * dx + n) // n2
            if flat[k]:
                added += 1
                flat[k] = INK
        return added

    def _long_segment(self, x0: int, y0: int, x1: int, y1: int) -> int:
        xs, ys = line_pixels(x0, y0, x1, y1)
        if self._brush is not None:
            bx, by = self._brush
            xs = (xs[:, None] + bx[None, :]).ravel()
            ys = (ys[:, None] + by[None, :]).ravel()
            # the brush overlaps itself along the line: count each pixel once
            flat = np.unique((ys - self._oy) * self._grid.shape[1] + (xs - self._ox))
            rows, cols = np.divmod(flat, self._grid.shape[1])
        else:
            rows, cols = ys - self._oy, xs - self._ox
        # white is 255 (non-zero), so the white pixels under the segment are the new ink
        added = int(np.count_nonzero(self._grid[rows, cols]))
        self._grid[rows, cols] = INK
        return added

    def _ensure(self, x0: int, y0: int, x1: int, y1: int) -> None:
        """Grow the backing array so that pixels x0..x1, y0..y1 fit (amortised O(1))."""
        h, w = self._grid.shape
        ox, oy = self._ox, self._oy
        if x0 >= ox and y0 >= oy and x1 < ox + w and y1 < oy + h:
            return
        # grow each short side by at least a chunk or half the current size, and past the
        # requested pixels by half a chunk (a long seed line can jump far at once)
        gx, gy, pad = max(self.chunk, w // 2), max(self.chunk, h // 2), self.chunk // 2
        nx0 = min(ox - gx, x0 - pad) if x0 < ox else ox
        ny0 = min(oy - gy, y0 - pad) if y0 < oy else oy
        nx1 = max(ox + w + gx, x1 + pad) if x1 >= ox + w else ox + w
        ny1 = max(oy + h + gy, y1 + pad) if y1 >= oy + h else oy + h
        grid = np.full((ny1 - ny0, nx1 - nx0), WHITE, dtype=np.uint8)
        grid[oy - ny0 : oy - ny0 + h, ox - nx0 : ox - nx0 + w] = self._grid
        self._set_grid(grid)
        self._ox, self._oy = nx0, ny0

    def _set_grid(self, grid: NDArray[np.uint8]) -> None:
        self._grid = grid
        self._flat = memoryview(grid.reshape(-1))  # fast per-pixel access (a view, no copy)

    # ------------------------------------------------------------------ views

    def crop(self, border: int = 0) -> NDArray[np.uint8]:
        """Read-only uint8 image (ink 0, white 255) of the ink bbox plus ``border`` per side.

        A view of the backing array where it fits, else a padded copy. With no ink yet it is
        a white ``(1 + 2·border)`` square around the pen's start.
        """
        if border < 0:
            raise ValueError(f"border must be >= 0, got {border}")
        box = self._bbox if self._bbox is not None else [0, 0, 0, 0]
        x0, y0, x1, y1 = box[0] - border, box[1] - border, box[2] + border, box[3] + border
        h, w = self._grid.shape
        r0, c0, r1, c1 = y0 - self._oy, x0 - self._ox, y1 - self._oy + 1, x1 - self._ox + 1
        if r0 >= 0 and c0 >= 0 and r1 <= h and c1 <= w:
            out = self._grid[r0:r1, c0:c1]
            if self._bbox is None:
                out = np.full(out.shape, WHITE, dtype=np.uint8)
            else:
                out = out.view()
        else:
            out = np.full((r1 - r0, c1 - c0), WHITE, dtype=np.uint8)
            if self._bbox is not None:
                sr0, sc0 = max(r0, 0), max(c0, 0)
                sr1, sc1 = min(r1, h), min(c1, w)
                out[sr0 - r0 : sr1 - r0, sc0 - c0 : sc1 - c0] = self._grid[sr0:sr1, sc0:sc1]
        out.flags.writeable = False
        return out

    def is_ink(self, x: int, y: int) -> bool:
        """Whether pixel ``(x, y)`` holds ink."""
        r, c = y - self._oy, x - self._ox
        h, w = self._grid.shape
        return 0 <= r < h and 0 <= c < w and self._grid[r, c] == INK


def downsample(image: NDArray[np.uint8], size: int) -> NDArray[np.uint8]:
    """Fit ``image`` (ink 0 on 255) into a ``size``×``size`` square, keeping its aspect.

    Each output pixel is the darkest input pixel it covers (max-pooling of ink), so a
    1-pixel line never vanishes when shrunk; smaller images are centred without scaling up.
    """
    if size < 1:
        raise ValueError(f"size must be >= 1, got {size}")
    h, w = image.shape
    scale = max(1, math.ceil(max(h, w) / size))
    hh, ww = math.ceil(h / scale), math.ceil(w / scale)
    padded = np.full((hh * scale, ww * scale), WHITE, dtype=np.uint8)
    padded[:h, :w] = image
    pooled = padded.reshape(hh, scale, ww, scale).min(axis=(1, 3))
    out = np.full((size, size), WHITE, dtype=np.uint8)
    top, left = (size - hh) // 2, (size - ww) // 2
    out[top : top + hh, left : left + ww] = pooled
    return out
