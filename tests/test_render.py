"""Renderers (sketch.render): pixel checks on PNG, XML checks on SVG, GIF frames, dispatch."""

from __future__ import annotations

import io
import json
import re
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
from PIL import Image

from vinci_cli.errors import InputError
from vinci_cli.sketch import render
from vinci_cli.sketch import strokes as S
from vinci_cli.sketch.formats import SketchRecord, read_sketches
from vinci_cli.sketch.shapes import seed_shape, seed_shape_names

SVG = "{http://www.w3.org/2000/svg}"


def _gray(img: Image.Image) -> np.ndarray:
    return np.asarray(img.convert("L"), dtype=np.int32)


def _path_points(d: str) -> np.ndarray:
    return np.array([[float(x), float(y)] for x, y in re.findall(r"[ML]([-\d.]+),([-\d.]+)", d)])


# --------------------------------------------------------------------------------- pen runs


def test_pen_runs_split_at_lifts_and_at_the_seed_end() -> None:
    s = seed_shape("square", size=10.0)  # 5 rows, one run of 4 lines
    runs = render.pen_runs(s, n_seed=3)
    assert [r.seed for r in runs] == [True, False]
    np.testing.assert_array_equal(runs[0].points[-1], runs[1].points[0])  # they share a point
    assert len(runs[0].points) + len(runs[1].points) == len(s) + 1
    assert [r.seed for r in render.pen_runs(s)] == [False]
    assert [r.seed for r in render.pen_runs(s, n_seed=len(s))] == [True]
    two = seed_shape("parallel-lines")
    assert [r.seed for r in render.pen_runs(two, n_seed=2)] == [True, False]
    dots = np.array([[0, 0, 1], [5, 5, 1]], dtype=np.float32)
    assert [len(r.points) for r in render.pen_runs(dots, 1)] == [1, 1]


# -------------------------------------------------------------------------------------- PNG


def test_png_circle_pixels() -> None:
    size, border = 200, 20
    style = render.RenderStyle(size=size, border=border, line_width=3, plain=True,
                               antialias=False)
    g = _gray(render.render_png(seed_shape("circle", points=181), style))
    assert g.shape == (size, size)
    assert set(np.unique(g)) <= {0, 255}
    # Ink on the circle (radius 80 around the centre) ...
    for a in np.linspace(0, 2 * np.pi, 36, endpoint=False):
        x, y = 100 + 80 * np.cos(a), 100 + 80 * np.sin(a)
        xi, yi = round(x), round(y)
        assert g[yi - 2 : yi + 3, xi - 2 : xi + 3].min() == 0, f"no ink near ({x:.0f}, {y:.0f})"
    # ... and white everywhere else: inside, outside the ring, and in the border.
    yy, xx = np.mgrid[0:size, 0:size]
    r = np.hypot(xx - 99.5, yy - 99.5)
    assert g[np.abs(r - 80) > 4].min() == 255
    assert g[: border - 3].min() == 255 and g[-(border - 3) :].min() == 255
    assert g[:, : border - 3].min() == 255 and g[:, -(border - 3) :].min() == 255


def test_png_border_is_honoured() -> None:
    for border in (0, 10, 50):
        st = render.RenderStyle(size=160, border=border, line_width=2, plain=True)
        g = _gray(render.render_png(seed_shape("square"), st))
        rows, cols = np.nonzero(g < 128)
        assert abs(rows.min() - border) <= 2 and abs(159 - rows.max() - border) <= 2
        assert abs(cols.min() - border) <= 2 and abs(159 - cols.max() - border) <= 2


def test_png_seed_colour_differs_from_the_continuation() -> None:
    s = seed_shape("circle", points=101)
    style = render.RenderStyle(size=200, border=20, line_width=4, antialias=False,
                               color="#0000ff", seed_color="#ff0000")
    px = np.asarray(render.render_png(SketchRecord(s, n_seed=51), style))
    # The seed is the first half (clockwise from the top: the right side), the rest the left.
    right, left = px[95:106, 175:185].reshape(-1, 3), px[95:106, 15:25].reshape(-1, 3)
    assert any(tuple(p) == (255, 0, 0) for p in right)
    assert not any(tuple(p) == (0, 0, 255) for p in right)
    assert any(tuple(p) == (0, 0, 255) for p in left)
    assert not any(tuple(p) == (255, 0, 0) for p in left)
    plain = np.asarray(render.render_png(SketchRecord(s, n_seed=51),
                                         render.RenderStyle(plain=True, color="#ff0000")))
    assert np.all(plain[..., 0] == plain[..., 1]) and np.all(plain[..., 1] == plain[..., 2])


def test_png_line_width_and_background() -> None:
    s = seed_shape("zigzag")
    thin = _gray(render.render_png(s, render.RenderStyle(line_width=1, plain=True)))
    thick = _gray(render.render_png(s, render.RenderStyle(line_width=8, plain=True)))
    assert (thick < 128).sum() > 4 * (thin < 128).sum() > 0
    bg = np.asarray(render.render_png(s, render.RenderStyle(background="#00ff00")))
    assert tuple(bg[0, 0]) == (0, 255, 0)


def test_png_degenerate_sketches_render() -> None:
    for s in (seed_shape("line"), np.array([[3, 4, 1]], np.float32), np.zeros((0, 3))):
        g = _gray(render.render_png(s, render.RenderStyle(plain=True)))
        assert g.shape == (256, 256)
    point = np.array([[3, 4, 1]], np.float32)
    dot = _gray(render.render_png(point, render.RenderStyle(plain=True, line_width=6, dots=True)))
    assert (dot < 128).sum() > 10  # with dots, a single point is a visible dot
    move = _gray(render.render_png(point, render.RenderStyle(plain=True, line_width=6)))
    assert (move < 128).sum() == 0  # by default it is a pen-up move: nothing is drawn
    # a zero-length pen-down line (what the env inks as one pixel) is drawn either way
    tap = np.array([[3, 4, 0], [0, 0, 1]], np.float32)
    assert (_gray(render.render_png(tap, render.RenderStyle(plain=True, line_width=6))) < 128
            ).sum() > 10


def test_pen_up_moves_are_not_drawn_and_do_not_frame_the_picture() -> None:
    # a 40-px horizontal line, then pen-up moves far away (what black-pixels agents do)
    s = np.array([[0, 0, 0], [40, 0, 1], [0, 300, 1], [-200, 0, 1]], np.float32)
    svg = render.render_svg(s, render.RenderStyle(plain=True))
    root = ElementTree.fromstring(svg)
    paths = [e for e in root.iter() if e.tag.endswith("path")]
    assert len(paths) == 1  # the line; the moves leave no dots
    vb = [float(v) for v in root.get("viewBox").replace(",", " ").split()]
    assert vb[2] > 40 and vb[3] < 40  # framed on the line, not on the 300-px moves
    g = _gray(render.render_png(s, render.RenderStyle(plain=True, border=8)))
    cols = np.flatnonzero((g < 128).any(axis=0))
    assert cols[-1] - cols[0] > 200  # the line fills the cell's width
    with_dots = render.render_svg(s, render.RenderStyle(plain=True, dots=True))
    dotted = ElementTree.fromstring(with_dots).iter()
    assert len([e for e in dotted if e.tag.endswith("path")]) == 3


def test_png_grid_fits_each_cell() -> None:
    small = seed_shape("square", size=5.0)
    big = seed_shape("square", size=500.0)
    st = render.RenderStyle(size=100, border=10, plain=True, columns=2)
    g = _gray(render.render_grid([small, big, small], st))
    assert g.shape == (200, 200)
    cells = [g[:100, :100], g[:100, 100:], g[100:, :100]]
    for cell in cells:
        rows, cols = np.nonzero(cell < 128)
        assert abs(rows.min() - 10) <= 2 and abs(cols.max() - 89) <= 2
    assert g[100:, 100:].min() == 255  # the unused fourth cell stays empty
    capt = render.RenderStyle(size=100, plain=True, captions=("a", "b", "c"))
    gc = _gray(render.render_grid([small, big, small], capt))
    assert gc.shape[0] > 200 and (gc[100:110] < 128).any()


def test_grid_of_all_seed_shapes_has_ink_in_every_cell() -> None:
    names = seed_shape_names()
    st = render.make_style(size=64, border=6, columns=6, plain=True)
    g = _gray(render.render_grid([seed_shape(n) for n in names], st))
    for k in range(len(names)):
        r, c = divmod(k, 6)
        assert (g[r * 64 : (r + 1) * 64, c * 64 : (c + 1) * 64] < 128).any(), names[k]


# -------------------------------------------------------------------------------------- SVG


def test_svg_circle_points_lie_on_the_circle() -> None:
    root = ElementTree.fromstring(render.render_svg(seed_shape("circle", size=100.0)))
    paths = root.findall(f"{SVG}path")
    assert len(paths) == 1
    pts = _path_points(paths[0].get("d"))
    assert len(pts) == len(seed_shape("circle"))
    np.testing.assert_allclose(np.hypot(pts[:, 0], pts[:, 1]), 50.0, atol=0.02)
    x0, y0, w, h = map(float, root.get("viewBox").replace(",", " ").split())
    assert x0 < pts[:, 0].min() and pts[:, 0].max() < x0 + w
    assert y0 < pts[:, 1].min() and pts[:, 1].max() < y0 + h
    assert paths[0].get("fill") == "none" and paths[0].get("stroke-linecap") == "round"


@pytest.mark.parametrize("name", seed_shape_names())
def test_svg_every_shape_one_path_per_stroke_inside_the_viewbox(name: str) -> None:
    s = seed_shape(name)
    root = ElementTree.fromstring(render.render_svg(s))
    paths = root.findall(f"{SVG}path")
    assert len(paths) == int(s[:, 2].sum())
    pts = np.concatenate([_path_points(p.get("d")) for p in paths])
    np.testing.assert_allclose(pts, S.to_absolute(s), atol=0.01)
    x0, y0, w, h = map(float, root.get("viewBox").replace(",", " ").split())
    assert np.all(pts >= [x0, y0]) and np.all(pts <= [x0 + w, y0 + h])


def test_svg_seed_colour_and_style() -> None:
    s = seed_shape("parallel-lines")
    st = render.RenderStyle(color="#0000ff", seed_color="#ff0000", size=300)
    root = ElementTree.fromstring(render.render_svg(SketchRecord(s, 2), st))
    assert [p.get("stroke") for p in root.findall(f"{SVG}path")] == ["#ff0000", "#0000ff"]
    assert float(root.get("width")) <= 300 and float(root.get("height")) == pytest.approx(300)
    plain = ElementTree.fromstring(render.render_svg(SketchRecord(s, 2),
                                                     render.RenderStyle(plain=True)))
    assert {p.get("stroke") for p in plain.findall(f"{SVG}path")} == {"#000000"}


def test_svg_grid_cells() -> None:
    recs = [seed_shape("circle"), seed_shape("parallel-lines", size=7.0), seed_shape("line")]
    st = render.RenderStyle(size=100, border=10, captions=("one", "two", "three"))
    root = ElementTree.fromstring(render.render_svg_grid(recs, st))
    paths = root.findall(f"{SVG}path")
    assert len(paths) == 4
    assert [t.text for t in root.findall(f"{SVG}text")] == ["one", "two", "three"]
    cells = [0, 1, 1, 2]
    for p, k in zip(paths, cells, strict=True):
        pts = _path_points(p.get("d"))
        r, c = divmod(k, 2)
        assert np.all(pts[:, 0] >= c * 100 + 9) and np.all(pts[:, 0] <= c * 100 + 91)
        assert np.all(pts[:, 1] >= r * (100 + 12)) and np.all(pts[:, 1] <= r * 112 + 100)


# -------------------------------------------------------------------------------------- GIF


def _gif(data: bytes) -> Image.Image:
    img = Image.open(io.BytesIO(data))
    assert img.format == "GIF"
    return img


def test_gif_one_frame_per_stroke() -> None:
    img = _gif(render.render_gif([seed_shape("parallel-lines")]))
    assert img.n_frames == 2
    durations = []
    inks = []
    for i in range(img.n_frames):
        img.seek(i)
        durations.append(img.info["duration"])
        inks.append(int((_gray(img) < 128).sum()))
    assert durations == [render.RenderStyle.frame_ms, render.RenderStyle.hold_ms]
    assert 0 < inks[0] < inks[1]


def test_gif_rows_per_frame_and_grid() -> None:
    circle = seed_shape("circle")  # 49 rows, one stroke
    img = _gif(render.render_gif([circle], render.RenderStyle(rows_per_frame=10)))
    assert img.n_frames == 5
    grid = _gif(render.render_gif([circle, seed_shape("fragment-corner"),
                                   seed_shape("fragment-dots")], render.RenderStyle(size=64)))
    assert grid.n_frames == 7  # the longest sketch, fragment-dots, has 7 strokes
    assert grid.size == (128, 128)


# --------------------------------------------------------------------------------- dispatch


@pytest.mark.parametrize("suffix", render.OUTPUT_SUFFIXES)
def test_write_sketches_by_suffix(tmp_path: Path, suffix: str) -> None:
    rec = SketchRecord(seed_shape("triangle"), 4, {"seed_shape": "triangle"})
    for n in (1, 3):
        if suffix in (".gcode", ".hpgl") and n > 1:
            with pytest.raises(InputError, match="one drawing"):
                render.write_sketches(tmp_path / f"x{n}{suffix}", [rec] * n)
            continue
        out = render.write_sketches(tmp_path / f"x{n}{suffix.upper()}", [rec] * n)
        raw = out.read_bytes()
        if suffix == ".gcode":
            assert raw.startswith(b"; vinci G-code") and raw.rstrip().endswith(b"M2")
        elif suffix == ".hpgl":
            assert raw.startswith(b"IN;") and b"PD" in raw
        elif suffix == ".png":
            assert raw.startswith(b"\x89PNG") and Image.open(out).size[0] == 256 * min(n, 2)
        elif suffix == ".gif":
            assert raw.startswith(b"GIF8")
        elif suffix == ".svg":
            assert len(ElementTree.fromstring(raw).findall(f"{SVG}path")) == n
        else:
            assert isinstance(json.loads(raw), dict if n == 1 else list)
            assert [r.n_seed for r in read_sketches(out)] == [4] * n
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "no temp files"


def test_write_sketches_accepts_arrays_and_one_record(tmp_path: Path) -> None:
    out = render.write_sketches(tmp_path / "a.svg", seed_shape("arc"))
    assert len(ElementTree.parse(out).getroot().findall(f"{SVG}path")) == 1
    out = render.write_sketches(tmp_path / "b.json", SketchRecord(seed_shape("arc")))
    assert isinstance(json.loads(out.read_text()), dict)


def test_bad_outputs_and_styles(tmp_path: Path) -> None:
    with pytest.raises(InputError) as err:
        render.check_output_path(tmp_path / "out.bmp")
    msg = str(err.value)
    assert "out.bmp" in msg and all(s in msg for s in render.OUTPUT_SUFFIXES)
    with pytest.raises(InputError, match="no suffix"):
        render.check_output_path(tmp_path / "out")
    (tmp_path / "d.png").mkdir()
    with pytest.raises(InputError, match="directory"):
        render.check_output_path(tmp_path / "d.png")
    for bad in ({"line_width": 0}, {"size": 4}, {"border": 500}, {"color": "nocolour"},
                {"columns": 0}, {"rows_per_frame": 0}, {"wobble": 1}):
        with pytest.raises(InputError):
            render.write_sketches(tmp_path / "x.png", [seed_shape("line")], **bad)
    with pytest.raises(InputError, match="no sketches"):
        render.write_sketches(tmp_path / "x.png", [])
    assert not (tmp_path / "x.png").exists(), "a failed write leaves nothing"
    assert render.make_style(size=None, border=3) == render.RenderStyle(border=3)
