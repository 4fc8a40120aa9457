"""The incremental rasteriser: lines, ink count, bbox, growth, crops."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image, ImageDraw

from vinci_cli.sketch.raster import (
    INK,
    PEN_DOWN,
    PEN_END,
    PEN_UP,
    WHITE,
    Canvas,
    downsample,
    line_pixels,
    to_pixel,
)
from vinci_cli.sketch.strokes import stroke3_to_polylines, stroke3_to_stroke5

coords = st.integers(-40, 40)


@given(coords, coords, coords, coords)
def test_line_is_one_pixel_8_connected_with_both_ends(x0, y0, x1, y1):
    xs, ys = line_pixels(x0, y0, x1, y1)
    assert (xs[0], ys[0]) == (x0, y0) and (xs[-1], ys[-1]) == (x1, y1)
    assert len(xs) == max(abs(x1 - x0), abs(y1 - y0)) + 1
    steps = np.abs(np.diff(np.stack([xs, ys])), dtype=np.int64)
    assert steps.max(initial=0) <= 1  # 8-connected
    assert len(set(zip(xs.tolist(), ys.tolist(), strict=True))) == len(xs)  # no repeats


def test_line_matches_pil_up_to_rounding_ties():
    rng = np.random.default_rng(0)
    exact = 0
    for _ in range(200):
        x0, y0, x1, y1 = (int(v) for v in rng.integers(0, 60, 4))
        im = Image.new("L", (64, 64), 255)
        ImageDraw.Draw(im).line([(x0, y0), (x1, y1)], fill=0, width=1)
        pil = np.argwhere(np.array(im) == 0)
        xs, ys = line_pixels(x0, y0, x1, y1)
        ours = np.stack([ys, xs], axis=1)
        assert len(pil) == len(ours)
        # every PIL pixel has one of ours within one pixel (only .5 ties round differently)
        dist = np.abs(pil[:, None, :] - ours[None, :, :]).max(axis=2).min(axis=1)
        assert dist.max() <= 1
        exact += set(map(tuple, pil)) == set(map(tuple, ours))
    assert exact > 150


def test_rounding_is_half_up_and_symmetric():
    assert [to_pixel(v) for v in (-1.5, -0.5, 0.49, 0.5, 2.5)] == [-1, 0, 0, 1, 3]


def test_pen_semantics_first_row_moves_then_lines_follow_the_previous_pen():
    c = Canvas()
    assert c.step(5, 5, PEN_DOWN) == 0  # the first row is a move from the origin
    assert c.step(10, 0, PEN_UP) == 11  # drawn: the previous row left the pen down
    assert c.step(0, 10, PEN_DOWN) == 0  # a move: the previous row lifted the pen
    assert c.step(0, 0, PEN_DOWN) == 1  # zero offset, pen down: a dot
    assert c.ink_pixels == 12
    assert c.bbox is not None and c.bbox == (5, 5, 15, 15)
    assert c.step(3, 3, PEN_END) == 0 and c.ended
    assert c.pen == (15.0, 15.0)  # an end row carries no offset
    with pytest.raises(ValueError, match="ended"):
        c.step(1, 1, PEN_DOWN)


def _reference_png(strokes3: np.ndarray, box) -> np.ndarray:
    """Re-render the whole sketch from scratch with PIL (independent of the canvas)."""
    im = Image.new("L", (box.width, box.height), 255)
    draw = ImageDraw.Draw(im)
    for line in stroke3_to_polylines(strokes3):
        pts = [(int(np.floor(x + 0.5)) - box.x0, int(np.floor(y + 0.5)) - box.y0) for x, y in line]
        if len(pts) > 1:  # a lone point (a run without a line) draws nothing
            draw.line(pts, fill=0, width=1)
    return np.array(im)


strokes3 = st.lists(
    st.tuples(
        st.floats(-30, 30, allow_nan=False),
        st.floats(-30, 30, allow_nan=False),
        st.sampled_from([0.0, 1.0]),
    ),
    min_size=2,
    max_size=40,
)


@settings(max_examples=60, deadline=None)
@given(strokes3)
def test_incremental_canvas_agrees_with_a_full_rerender(rows):
    s3 = np.array(rows, dtype=np.float32)
    c = Canvas(chunk=16)  # small chunks: exercise growth
    c.draw(stroke3_to_stroke5(s3, end=False))
    img = c.crop(0)
    assert c.ink_pixels == int((img == INK).sum())  # the count kept incrementally is exact
    if c.bbox is None:
        assert c.ink_pixels == 0
        assert all(len(p) < 2 for p in stroke3_to_polylines(s3))  # no pen-down line at all
        return
    ink = np.argwhere(img == INK)
    assert ink.min(axis=0).tolist() == [0, 0]
    assert ink.max(axis=0).tolist() == [c.bbox.height - 1, c.bbox.width - 1]
    ref = np.argwhere(_reference_png(s3, c.bbox) == INK)
    # the same drawing up to the .5-tie rounding of single pixels: every pixel of either
    # image has a pixel of the other within one pixel (Chebyshev distance)
    dist = np.abs(ref[:, None, :] - ink[None, :, :]).max(axis=2)
    assert dist.min(axis=1).max() <= 1 and dist.min(axis=0).max() <= 1


def test_canvas_grows_without_limit_and_keeps_the_ink():
    c = Canvas(chunk=32)
    c.step(0, 0, PEN_DOWN)
    c.step(0, 0, PEN_DOWN)
    c.step(5000, -3000, PEN_UP)  # one long seed-like line far off the backing array
    assert c.ink_pixels == 5001
    assert c.bbox == (0, -3000, 5000, 0)
    h, w = c.backing_shape
    assert h >= 3001 and w >= 5001
    assert c.is_ink(0, 0) and c.is_ink(5000, -3000) and not c.is_ink(-10, 10)


def test_crop_is_read_only_with_a_white_border_and_an_empty_canvas_is_white():
    c = Canvas()
    empty = c.crop(3)
    assert empty.shape == (7, 7) and (empty == WHITE).all()
    c.step(0, 0, PEN_DOWN)
    c.step(9, 4, PEN_UP)
    img = c.crop(2)
    assert img.shape == (5 + 4, 10 + 4) and img.dtype == np.uint8
    assert (img[:2] == WHITE).all() and (img[:, -2:] == WHITE).all()
    assert img[2, 2] == INK and img[-3, -3] == INK
    with pytest.raises(ValueError):
        img[0, 0] = 0
    far = c.crop(500)  # beyond the backing array: a padded copy
    assert far.shape == (5 + 1000, 10 + 1000) and int((far == INK).sum()) == c.ink_pixels


def test_wide_lines_count_each_pixel_once():
    c = Canvas(line_width=3)
    c.step(0, 0, PEN_DOWN)
    c.step(10, 0, PEN_UP)
    assert c.ink_pixels == (11 + 2) * 3 == int((c.crop(0) == INK).sum())


def test_downsample_keeps_thin_lines_and_the_aspect():
    img = np.full((10, 384), WHITE, dtype=np.uint8)
    img[5, :] = INK
    small = downsample(img, 32)
    assert small.shape == (32, 32)
    assert (small == INK).sum() == 32  # the 1-pixel line survives max-pooling
    tiny = np.full((3, 3), WHITE, dtype=np.uint8)
    tiny[1, 1] = INK
    assert (downsample(tiny, 16) == INK).sum() == 1  # small images are not scaled up


@settings(max_examples=30, deadline=None)
@given(strokes3)
def test_python_and_numpy_segment_paths_draw_the_same_pixels(rows):
    import vinci_cli.sketch.raster as raster

    s5 = stroke3_to_stroke5(np.array(rows, dtype=np.float32), end=False)
    fast = Canvas()
    fast.draw(s5)
    old = raster.SHORT_SEGMENT
    raster.SHORT_SEGMENT = -1  # force the numpy path for every segment
    try:
        slow = Canvas()
        slow.draw(s5)
    finally:
        raster.SHORT_SEGMENT = old
    assert fast.ink_pixels == slow.ink_pixels and fast.bbox == slow.bbox
    np.testing.assert_array_equal(fast.crop(1), slow.crop(1))
