"""Pen-plotter output: G-code and HPGL parsed back and compared with the sketch's lines."""

from __future__ import annotations

import re

import numpy as np
import pytest

from vinci_cli.errors import InputError
from vinci_cli.sketch.plotter import (
    PenProfile,
    PlotStyle,
    drawn_polylines,
    make_plot_style,
    order_polylines,
    parse_paper,
    render_gcode,
    render_hpgl,
    travel_length,
)
from vinci_cli.sketch.shapes import seed_shape
from vinci_cli.sketch.strokes import polylines_to_stroke3

WORD = re.compile(r"([A-Z])(-?\d+(?:\.\d+)?)")


def parse_gcode(text: str, pen: PenProfile) -> tuple[list[np.ndarray], list[str]]:
    """A small GRBL interpreter: the pen-down paths (absolute mm) and every problem seen."""
    x = y = 0.0
    z = None
    down = False
    paths: list[list[tuple[float, float]]] = []
    problems = []
    for raw in text.splitlines():
        line = raw.split(";")[0].strip()
        if not line:
            continue
        if pen.kind == "servo" and line == pen.servo_down:
            down = True
            paths.append([(x, y)])
            continue
        if pen.kind == "servo" and line == pen.servo_up:
            down = False
            continue
        words = dict(WORD.findall(line))
        code = line.split()[0]
        if code in ("G21", "G90", "G17", "M2", "G4"):
            continue
        if code not in ("G0", "G1"):
            problems.append(f"unknown command {line!r}")
            continue
        if "Z" in words:
            z = float(words["Z"])
            now_down = z <= pen.z_down
            if now_down and not down:
                paths.append([(x, y)])
            down = now_down
        if "X" in words or "Y" in words:
            nx, ny = float(words.get("X", x)), float(words.get("Y", y))
            if down:
                if code == "G0":
                    problems.append(f"rapid move with the pen down: {line!r}")
                paths[-1].append((nx, ny))
            x, y = nx, ny
    if down:
        problems.append("the pen is left down at the end")
    return [np.array(p) for p in paths if len(p) > 1], problems


def _normalise(lines: list[np.ndarray], flip: bool) -> list[np.ndarray]:
    pts = np.concatenate(lines)
    lo, span = pts.min(axis=0), np.ptp(pts, axis=0).max()
    out = []
    for p in lines:
        q = (p - lo) / span
        if flip:
            q[:, 1] = np.ptp(pts[:, 1]) / span - q[:, 1]
        out.append(q)
    return out


def same_paths(a: list[np.ndarray], b: list[np.ndarray]) -> bool:
    """Every path of ``a`` matches one of ``b`` (either direction), one to one."""
    left = list(b)
    for p in a:
        for i, q in enumerate(left):
            if len(p) == len(q) and (np.allclose(p, q, atol=2e-3)
                                     or np.allclose(p, q[::-1], atol=2e-3)):
                del left[i]
                break
        else:
            return False
    return not left


SKETCH = polylines_to_stroke3([
    np.array([[0, 0], [40, 0], [40, 30]]),
    np.array([[200, 100], [210, 120]]),
    np.array([[45, 35], [60, 50], [80, 50], [80, 90]]),
    np.array([[190, 95], [150, 150]]),
])


@pytest.mark.parametrize("pen", [PenProfile(), PenProfile(kind="servo")])
@pytest.mark.parametrize("paper", ["A4", "A5", "A4-landscape", "200x150mm"])
def test_gcode_draws_the_sketch_polylines_inside_the_margins(pen, paper):
    style = PlotStyle(parse_paper(paper), 12.0, pen)
    paths, problems = parse_gcode(render_gcode(SKETCH, style), pen)
    assert not problems
    expected = drawn_polylines(SKETCH)
    assert same_paths(_normalise(paths, flip=True), _normalise(expected, flip=False))
    pts = np.concatenate(paths)
    w, h = style.paper.width, style.paper.height
    assert pts[:, 0].min() >= 12 - 1e-3 and pts[:, 0].max() <= w - 12 + 1e-3
    assert pts[:, 1].min() >= 12 - 1e-3 and pts[:, 1].max() <= h - 12 + 1e-3
    # the drawing fills the drawable area along one side (aspect kept, centred)
    fill = np.ptp(pts, axis=0) / np.array([w - 24, h - 24])
    assert fill.max() == pytest.approx(1.0, abs=1e-3)


def test_y_is_flipped_so_the_drawing_comes_out_upright():
    # a line going down the screen (y grows) goes down the paper (y shrinks)
    s = polylines_to_stroke3([np.array([[0, 0], [0, 100]])])
    paths, _ = parse_gcode(render_gcode(s, PlotStyle(order=False)), PenProfile())
    assert paths[0][0, 1] > paths[0][-1, 1]


def test_ordering_shortens_travel_and_keeps_every_stroke():
    lines = drawn_polylines(SKETCH)
    ordered = order_polylines(lines)
    assert travel_length(ordered) < travel_length(lines)
    assert same_paths(ordered, lines)
    unordered = PlotStyle(order=False)
    paths, _ = parse_gcode(render_gcode(SKETCH, unordered), PenProfile())
    ordered_paths, _ = parse_gcode(render_gcode(SKETCH, PlotStyle()), PenProfile())
    assert travel_length(ordered_paths) < travel_length(paths)


def test_profiles_and_feeds_are_written():
    servo = PenProfile(kind="servo", servo_down="M3 S90", servo_up="M3 S0", dwell_s=0.3,
                       draw_feed=900)
    text = render_gcode(SKETCH, PlotStyle(pen=servo))
    assert text.count("M3 S90") == 4 and "G4 P0.3" in text and "F900" in text
    assert text.splitlines()[-1] == "M2" and "G21" in text and "G90" in text
    z = render_gcode(SKETCH, PlotStyle(pen=PenProfile(z_up=3, z_down=-0.5)))
    assert "G0 Z3" in z and "G1 Z-0.5 F600" in z


def test_hpgl_round_trip():
    style = PlotStyle(parse_paper("A5"))
    text = render_hpgl(SKETCH, style)
    paths = []
    for cmd in text.replace("\n", "").split(";"):
        nums = [int(v) for v in re.findall(r"-?\d+", cmd[2:])]
        if cmd.startswith("PU") and nums:
            paths.append([nums[:2]])
        elif cmd.startswith("PD"):
            paths[-1] += [nums[i:i + 2] for i in range(0, len(nums), 2)]
    got = [np.array(p, dtype=float) / 40 for p in paths if len(p) > 1]
    g = parse_gcode(render_gcode(SKETCH, style), PenProfile())[0]
    assert same_paths(_normalise(got, False), _normalise(g, False))


def test_a_real_seed_shape():
    circle = seed_shape("circle")
    paths, problems = parse_gcode(render_gcode(circle, PlotStyle()), PenProfile())
    assert not problems and len(paths) == len(drawn_polylines(circle))


@pytest.mark.parametrize("paper", ["B7", "10x10mm", "axbmm", "A4-sideways", "5000x100"])
def test_bad_paper(paper):
    with pytest.raises(InputError, match="paper"):
        parse_paper(paper)


def test_bad_profiles():
    with pytest.raises(InputError, match="z_up"):
        PenProfile(z_up=0, z_down=1)
    with pytest.raises(InputError, match="'z' or 'servo'"):
        make_plot_style(pen="laser")
    with pytest.raises(InputError, match="margin"):
        make_plot_style("A6", margin=60)


def test_cli_draw_writes_gcode(runner, tmp_path):
    from vinci_cli.cli import app

    out = tmp_path / "x.gcode"
    r = runner.invoke(app, ["draw", "--seed-shape", "circle", "-o", str(out), "--paper", "A5",
                            "--seed", "1", "--max-len", "20"])
    assert r.exit_code == 0, r.output
    text = out.read_text()
    assert "paper A5 148 x 210 mm" in text
    assert not parse_gcode(text, PenProfile())[1]
    r = runner.invoke(app, ["draw", "--seed-shape", "circle", "-o", str(tmp_path / "x.png"),
                            "--paper", "A5"])
    assert r.exit_code == 2 and "go with a .gcode" in r.output
    r = runner.invoke(app, ["draw", "--seed-shape", "circle", "-o", str(out), "-n", "2"])
    assert r.exit_code == 2 and "one drawing" in r.output
