"""The read-only sketch a reward sees.

A :class:`Sketch` is a thin view over the environment's stroke log and incremental
:class:`~vinci_cli.sketch.raster.Canvas`: nothing is re-rendered when a reward asks for the ink
count, the bbox or the cropped raster, so rewards stay cheap per step.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vinci_cli.sketch.raster import Canvas, PixelBox
from vinci_cli.sketch.strokes import as_stroke3, as_stroke5, stroke3_to_stroke5, stroke5_to_stroke3


class StrokeLog:
    """Growable float32 ``(N, 5)`` stroke-5 log (amortised O(1) append)."""

    def __init__(self, capacity: int = 256) -> None:
        self._rows = np.zeros((max(capacity, 1), 5), dtype=np.float32)
        self.n = 0

    def clear(self) -> None:
        self.n = 0

    def append(self, row: ArrayLike) -> None:
        if self.n == len(self._rows):
            grown = np.zeros((2 * len(self._rows), 5), dtype=np.float32)
            grown[: self.n] = self._rows[: self.n]
            self._rows = grown
        self._rows[self.n] = row
        self.n += 1

    def extend(self, rows: NDArray[np.float32]) -> None:
        for row in rows:
            self.append(row)

    def view(self) -> NDArray[np.float32]:
        """Read-only view of the rows so far (appends leave it unchanged; a ``clear()``
        and new rows — the next episode — overwrite it, so copy it to keep it)."""
        out = self._rows[: self.n].view()
        out.flags.writeable = False
        return out


class Sketch:
    """What a reward gets: the sketch so far, read-only.

    Every attribute reads the live canvas and stroke log, so it always describes the sketch
    as it is now; copy what you want to keep past the episode.
    """

    __slots__ = ("_canvas", "_log", "_n_seed")

    def __init__(self, canvas: Canvas, log: StrokeLog, n_seed: int = 0) -> None:
        self._canvas = canvas
        self._log = log
        self._n_seed = n_seed

    @classmethod
    def from_strokes(cls, strokes: ArrayLike, line_width: int = 1, n_seed: int = 0) -> Sketch:
        """Rasterise a whole stroke-3 ``(N, 3)`` or stroke-5 ``(N, 5)`` sketch (in pixels)."""
        arr = np.asarray(strokes, dtype=np.float32)
        if arr.size == 0:
            rows = np.zeros((0, 5), dtype=np.float32)
        elif arr.ndim == 2 and arr.shape[1] == 3:
            rows = stroke3_to_stroke5(as_stroke3(arr), end=False)
        else:
            rows = as_stroke5(arr)
        canvas, log = Canvas(line_width=line_width), StrokeLog(len(rows))
        canvas.draw(rows)
        log.extend(rows)
        return cls(canvas, log, n_seed)

    @property
    def strokes(self) -> NDArray[np.float32]:
        """Stroke-5 rows in pixels, float32 ``(N, 5)``, read-only (seed rows first)."""
        return self._log.view()

    def stroke3(self) -> NDArray[np.float32]:
        """The sketch as a new stroke-3 array (pixels), stopping at an end row."""
        return stroke5_to_stroke3(self._log.view())

    def raster(self, border: int = 0) -> NDArray[np.uint8]:
        """Read-only uint8 H×W image, ink 0 on white 255, cropped to the ink bbox plus
        ``border`` white pixels on each side (a white square when nothing is drawn)."""
        return self._canvas.crop(border)

    @property
    def bbox(self) -> PixelBox | None:
        """Inclusive ink bbox in pixels (``width``/``height``/``area``), None if empty."""
        return self._canvas.bbox

    @property
    def ink_pixels(self) -> int:
        """Number of ink pixels."""
        return self._canvas.ink_pixels

    @property
    def n_seed(self) -> int:
        """How many of the first rows came from the seed drawing (not the agent)."""
        return self._n_seed

    @property
    def ended(self) -> bool:
        """Whether the sketch ended with a p3 row."""
        return self._canvas.ended

    def __repr__(self) -> str:
        return f"Sketch(rows={self._log.n}, n_seed={self._n_seed}, ink_pixels={self.ink_pixels})"
