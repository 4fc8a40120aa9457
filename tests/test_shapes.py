"""Seed shapes (vinci_cli.sketch.shapes): every name, sizes, points, closedness, errors."""

from __future__ import annotations

import numpy as np
import pytest

from vinci_cli.errors import InputError
from vinci_cli.sketch import shapes
from vinci_cli.sketch import strokes as S

NAMES = shapes.seed_shape_names()
CLOSED = {"circle", "square", "triangle", "egg"}
REQUIRED = {"circle", "square", "triangle", "line", "zigzag", "arc", "spiral",
            "parallel-lines", "egg"}


def test_the_required_shapes_and_fragments_exist() -> None:
    assert REQUIRED <= set(NAMES)
    fragments = [n for n in NAMES if n.startswith("fragment-")]
    assert 6 <= len(fragments) <= 10
    assert list(shapes.SEED_SHAPES) == NAMES
    assert all(isinstance(d, str) and d for d in shapes.SEED_SHAPES.values())
    with pytest.raises(TypeError):
        shapes.SEED_SHAPES["new"] = "x"  # type: ignore[index]


@pytest.mark.parametrize("name", NAMES)
def test_every_shape_is_canonical_stroke3(name: str) -> None:
    s = shapes.seed_shape(name)
    assert s.dtype == np.float32 and s.ndim == 2 and s.shape[1] == 3 and len(s) >= 2
    assert np.all(np.isfinite(s))
    assert set(np.unique(s[:, 2])) <= {0.0, 1.0}
    assert s[0, 2] == 0, "the first row moves to the start point and the pen goes down"
    assert s[-1, 2] == 1, "a canonical sketch ends with the pen lifted"
    assert S.ink_length(s) > 0


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("size", [10.0, 100.0, 255.0])
def test_size_is_the_extent_and_scales_linearly(name: str, size: float) -> None:
    s = shapes.seed_shape(name, size=size)
    box = S.bbox(s)
    assert 0.5 * size <= max(box.width, box.height) <= 1.1 * size
    # Centred on the origin (within the shape's own asymmetry).
    assert abs((box.min_x + box.max_x) / 2) <= 0.3 * size
    assert abs((box.min_y + box.max_y) / 2) <= 0.3 * size
    base = shapes.seed_shape(name, size=1.0)
    np.testing.assert_allclose(s[:, :2], base[:, :2] * size, rtol=1e-4, atol=1e-3)


@pytest.mark.parametrize("name", NAMES)
def test_deterministic_and_points_control_sampling(name: str) -> None:
    np.testing.assert_array_equal(shapes.seed_shape(name), shapes.seed_shape(name))
    coarse = shapes.seed_shape(name, points=8)
    fine = shapes.seed_shape(name, points=64)
    assert len(fine) > len(coarse)
    # Finer sampling of the same figure keeps its extent.
    a, b = S.bbox(coarse), S.bbox(fine)
    assert max(b.width, b.height) == pytest.approx(max(a.width, a.height), rel=0.15)


@pytest.mark.parametrize("name", NAMES)
def test_closed_shapes_close_and_fragments_stay_open(name: str) -> None:
    lines = S.stroke3_to_polylines(shapes.seed_shape(name))
    gaps = [float(np.hypot(*(line[-1] - line[0]))) for line in lines]
    if name in CLOSED:
        assert len(lines) == 1 and gaps[0] < 1e-3
    elif name.startswith("fragment-"):
        assert len(lines) > 1 or gaps[0] > 5.0, "an incomplete figure leaves a gap"


def test_circle_points_lie_on_the_circle() -> None:
    pts = S.to_absolute(shapes.seed_shape("circle", size=80.0))
    np.testing.assert_allclose(np.hypot(pts[:, 0], pts[:, 1]), 40.0, atol=1e-3)
    np.testing.assert_allclose(pts[0], [0.0, -40.0], atol=1e-4)  # starts at the top


def test_polygons_keep_their_corners_when_subdivided() -> None:
    pts = S.to_absolute(shapes.seed_shape("square", size=10.0, points=21))
    assert len(pts) == 21
    for corner in ([-5, -5], [5, -5], [5, 5], [-5, 5]):
        assert np.min(np.hypot(*(pts - corner).T)) < 1e-5
    tri = S.to_absolute(shapes.seed_shape("triangle"))
    assert len(tri) == 4


def test_parallel_lines_are_two_parallel_strokes() -> None:
    a, b = S.stroke3_to_polylines(shapes.seed_shape("parallel-lines"))
    da, db = a[-1] - a[0], b[-1] - b[0]
    assert abs(da[0] * db[1] - da[1] * db[0]) < 1e-3
    assert abs(a[0, 0] - b[0, 0]) > 10


def test_egg_is_narrower_at_the_top() -> None:
    pts = S.to_absolute(shapes.seed_shape("egg", size=100.0, points=201))
    top = pts[pts[:, 1] < -25]
    bottom = pts[pts[:, 1] > 25]
    assert np.ptp(top[:, 0]) < np.ptp(bottom[:, 0])


def test_unknown_name_lists_the_valid_ones() -> None:
    with pytest.raises(InputError) as err:
        shapes.seed_shape("circel")
    msg = str(err.value)
    assert "\n" not in msg and "'circel'" in msg
    assert all(n in msg for n in NAMES)


@pytest.mark.parametrize("kwargs", [{"size": 0}, {"size": -5}, {"size": float("nan")},
                                    {"points": 1}])
def test_bad_size_or_points(kwargs: dict) -> None:
    with pytest.raises(InputError):
        shapes.seed_shape("circle", **kwargs)


def test_seed_spec_blank_name_and_size():
    import numpy as np

    from vinci_cli.sketch.shapes import seed_shape, seed_spec

    assert seed_spec("blank").shape == (0, 3)
    assert np.array_equal(seed_spec("egg"), seed_shape("egg"))
    assert np.array_equal(seed_spec("egg@160"), seed_shape("egg", 160.0))


def test_seed_spec_bad_size_names_the_spec():
    import pytest

    from vinci_cli.errors import InputError
    from vinci_cli.sketch.shapes import seed_spec

    with pytest.raises(InputError, match="'egg@big'"):
        seed_spec("egg@big")
    with pytest.raises(InputError, match="unknown seed shape"):
        seed_spec("nope@10")
