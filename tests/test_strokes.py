"""Property tests of the stroke formats and stroke math (vinci_cli.sketch.strokes)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from vinci_cli.sketch import strokes as S

settings.register_profile("vinci", max_examples=60, deadline=None)
settings.load_profile("vinci")

# Integer pixel coordinates keep float32 sums exact, so round trips can be compared exactly.
coord = st.integers(min_value=-500, max_value=500)
point = st.tuples(coord, coord)
polyline = st.lists(point, min_size=1, max_size=12).map(lambda p: np.array(p, dtype=np.float64))
polylines = st.lists(polyline, min_size=1, max_size=6)


@st.composite
def canonical_stroke3(draw: st.DrawFn) -> np.ndarray:
    """A canonical stroke-3 sketch: integer offsets, lift 0/1, last row lifted."""
    n = draw(st.integers(min_value=1, max_value=40))
    offsets = draw(arrays(np.int32, (n, 2), elements=st.integers(-300, 300)))
    lift = draw(arrays(np.int32, (n,), elements=st.integers(0, 1)))
    lift[-1] = 1
    return np.column_stack([offsets, lift]).astype(np.float32)


def _brute_ink(lines: list[np.ndarray]) -> float:
    return float(sum(np.hypot(*np.diff(p, axis=0).T).sum() for p in lines if len(p) > 1))


# ------------------------------------------------------------------------ stroke-3 ↔ stroke-5


@given(canonical_stroke3())
def test_stroke3_stroke5_round_trip(s3: np.ndarray) -> None:
    s5 = S.stroke3_to_stroke5(s3)
    assert s5.shape == (len(s3) + 1, 5)
    np.testing.assert_array_equal(s5[-1], S.END_TOKEN)
    assert np.all(s5[:-1, 2:5].sum(axis=1) == 1)  # one-hot pens
    np.testing.assert_array_equal(S.stroke5_to_stroke3(s5), s3)


@given(canonical_stroke3())
def test_stroke5_round_trip_without_end_token(s3: np.ndarray) -> None:
    s5 = S.stroke3_to_stroke5(s3, end=False)
    assert s5.shape == (len(s3), 5)
    back = S.stroke3_to_stroke5(S.stroke5_to_stroke3(s5), end=False)
    np.testing.assert_array_equal(back, s5)


@given(canonical_stroke3(), canonical_stroke3())
def test_stroke5_to_stroke3_stops_at_the_end_row(a: np.ndarray, b: np.ndarray) -> None:
    padded = np.concatenate([S.stroke3_to_stroke5(a), S.stroke3_to_stroke5(b)])
    np.testing.assert_array_equal(S.stroke5_to_stroke3(padded), a)


def test_stroke5_soft_pens_take_the_argmax() -> None:
    soft = np.array([[1, 2, 0.7, 0.2, 0.1], [3, 4, 0.1, 0.8, 0.1], [0, 0, 0.1, 0.2, 0.7]])
    np.testing.assert_array_equal(S.stroke5_to_stroke3(soft), [[1, 2, 0], [3, 4, 1]])


def test_wrong_shapes_are_value_errors() -> None:
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        S.as_stroke3(np.zeros((4, 5)))
    with pytest.raises(ValueError, match=r"\(N, 5\)"):
        S.stroke5_to_stroke3(np.zeros((4, 3)))
    assert S.as_stroke3([]).shape == (0, 3)


# ------------------------------------------------------------------------ stroke-3 ↔ polylines


@given(polylines)
def test_polylines_round_trip(lines: list[np.ndarray]) -> None:
    s3 = S.polylines_to_stroke3(lines)
    assert s3[-1, 2] == 1 and int(s3[:, 2].sum()) == len(lines)
    back = S.stroke3_to_polylines(s3)
    assert len(back) == len(lines)
    for got, want in zip(back, lines, strict=True):
        np.testing.assert_array_equal(got, want)


@given(canonical_stroke3())
def test_stroke3_polylines_round_trip(s3: np.ndarray) -> None:
    np.testing.assert_array_equal(S.polylines_to_stroke3(S.stroke3_to_polylines(s3)), s3)


@given(polylines, point)
def test_polylines_origin_is_respected(lines: list[np.ndarray], origin: tuple[int, int]) -> None:
    s3 = S.polylines_to_stroke3(lines, origin=origin)
    np.testing.assert_array_equal(S.to_absolute(s3, origin)[0], lines[0][0])


# ------------------------------------------------------------------------ bbox, length, scale


@given(canonical_stroke3())
def test_bbox_matches_the_points(s3: np.ndarray) -> None:
    pts = np.concatenate(S.stroke3_to_polylines(s3))
    box = S.bbox(s3)
    assert box == (pts[:, 0].min(), pts[:, 1].min(), pts[:, 0].max(), pts[:, 1].max())
    assert box.width >= 0 and box.height >= 0


@given(canonical_stroke3(), point)
def test_bbox_moves_with_translate_and_survives_stroke5(s3: np.ndarray, d: tuple[int, int]
                                                        ) -> None:
    box = S.bbox(s3)
    moved = S.bbox(S.translate(s3, *d))
    assert moved == (box.min_x + d[0], box.min_y + d[1], box.max_x + d[0], box.max_y + d[1])
    assert S.bbox(S.stroke5_to_stroke3(S.stroke3_to_stroke5(s3))) == box


@given(polylines)
def test_ink_length_is_the_drawn_length(lines: list[np.ndarray]) -> None:
    s3 = S.polylines_to_stroke3(lines)
    assert S.ink_length(s3) == pytest.approx(_brute_ink(lines), rel=1e-5, abs=1e-3)


@given(canonical_stroke3(), point, st.floats(0.1, 50.0))
def test_ink_length_translation_invariant_and_scales(s3: np.ndarray, d: tuple[int, int],
                                                     f: float) -> None:
    ink = S.ink_length(s3)
    assert S.ink_length(S.translate(s3, *d)) == pytest.approx(ink, rel=1e-5, abs=1e-3)
    assert S.ink_length(S.normalise(s3, f)) == pytest.approx(ink / f, rel=1e-4, abs=1e-3)


def test_ink_length_ignores_pen_up_moves() -> None:
    s3 = np.array([[0, 0, 0], [3, 4, 1], [100, 0, 0], [0, 1, 1]], dtype=np.float32)
    assert S.ink_length(s3) == pytest.approx(6.0)


@given(canonical_stroke3(), st.floats(0.01, 100.0))
def test_normalise_round_trip(s3: np.ndarray, f: float) -> None:
    n = S.normalise(s3, f)
    np.testing.assert_array_equal(n[:, 2], s3[:, 2])
    np.testing.assert_allclose(S.denormalise(n, f), s3, rtol=1e-5, atol=1e-3)


def test_dataset_scale_factor_is_the_offset_std() -> None:
    a = np.array([[1, -1, 0], [3, 5, 1]], dtype=np.float32)
    b = np.array([[-2, 0, 1]], dtype=np.float32)
    assert S.dataset_scale_factor([a, b]) == pytest.approx(np.std([1, -1, 3, 5, -2, 0]))
    with pytest.raises(ValueError):
        S.dataset_scale_factor([])
    with pytest.raises(ValueError):
        S.dataset_scale_factor([np.zeros((3, 3))])
    with pytest.raises(ValueError):
        S.normalise(a, 0.0)


@given(canonical_stroke3(), st.floats(0.5, 400.0))
def test_clip_bounds(s3: np.ndarray, m: float) -> None:
    c = S.clip_offsets(s3, m)
    assert np.all(np.abs(c[:, 0:2]) <= np.float32(m))
    np.testing.assert_array_equal(c[:, 2], s3[:, 2])
    inside = np.abs(s3[:, 0:2]) <= m
    np.testing.assert_array_equal(c[:, 0:2][inside], s3[:, 0:2][inside])
    with pytest.raises(ValueError):
        S.clip_offsets(s3, 0)


# -------------------------------------------------------------------------------------- RDP


def _dist_to_polyline(p: np.ndarray, line: np.ndarray) -> float:
    if len(line) == 1:
        return float(np.hypot(*(p - line[0])))
    best = np.inf
    for a, b in itertools.pairwise(line):
        ab = b - a
        t = 0.0 if not ab.any() else float(np.clip((p - a) @ ab / (ab @ ab), 0, 1))
        best = min(best, float(np.hypot(*(p - (a + t * ab)))))
    return best


@given(st.lists(point, min_size=1, max_size=25).map(np.array), st.floats(0.0, 60.0))
def test_rdp_keeps_end_points_and_error_within_epsilon(pts: np.ndarray, eps: float) -> None:
    out = S.rdp(pts, eps).astype(np.float64)
    np.testing.assert_array_equal(out[0], pts[0])
    np.testing.assert_array_equal(out[-1], pts[-1])
    assert len(out) <= len(pts)
    # The result is a subsequence of the input ...
    rows = [tuple(r) for r in pts]
    idx = 0
    for r in map(tuple, out):
        idx = rows.index(r, idx) + 1
    # ... and every input point lies within epsilon of it.
    for p in pts.astype(np.float64):
        assert _dist_to_polyline(p, out) <= eps + 1e-6


def test_smooth_polyline_keeps_ends_and_lines_and_damps_zigzags() -> None:
    zig = np.array([[0, 0], [1, 1], [2, -1], [3, 1], [4, 0]], dtype=np.float64)
    once = S.smooth_polyline(zig)
    np.testing.assert_allclose(once[[0, -1]], zig[[0, -1]])
    np.testing.assert_allclose(once[1:-1, 1], [0.25, 0.0, 0.25])  # (1, 2, 1) / 4
    np.testing.assert_allclose(S.smooth_polyline(zig, 0), zig)
    line = np.stack([np.linspace(0, 9, 10), 2 * np.linspace(0, 9, 10) + 1], axis=1)
    np.testing.assert_allclose(S.smooth_polyline(line, 3), line, atol=1e-5)
    assert S.smooth_polyline(zig[:2], 4).shape == (2, 2)
    with pytest.raises(ValueError, match="passes"):
        S.smooth_polyline(zig, -1)


def test_rdp_keeps_an_overshoot() -> None:
    # Out along the line and back: the turning point is 5 px from the result without it.
    np.testing.assert_array_equal(S.rdp([(0, 0), (10, 0), (5, 0)], 1.0),
                                  [(0, 0), (10, 0), (5, 0)])
    np.testing.assert_array_equal(S.rdp([(0, 0), (1, 0.1), (2, 0), (4, 0)], 0.5),
                                  [(0, 0), (4, 0)])
    with pytest.raises(ValueError):
        S.rdp([(0, 0)], -1)


@given(polylines, st.floats(0.0, 20.0))
def test_simplify_keeps_strokes_and_bbox_within_epsilon(lines: list[np.ndarray], eps: float
                                                        ) -> None:
    s3 = S.polylines_to_stroke3(lines)
    out = S.simplify(s3, eps)
    assert int(out[:, 2].sum()) == int(s3[:, 2].sum())
    a, b = S.bbox(s3), S.bbox(out)
    for u, v in zip(a, b, strict=True):
        assert abs(u - v) <= eps + 1e-4


# -------------------------------------------------------------------------------- the rest


@given(canonical_stroke3(), canonical_stroke3())
def test_concat_continues_from_the_last_point(a: np.ndarray, b: np.ndarray) -> None:
    c = S.concat(a, b)
    assert len(c) == len(a) + len(b)
    np.testing.assert_array_equal(S.to_absolute(c)[len(a):], S.to_absolute(b) +
                                  S.to_absolute(a)[-1])


def test_check_finite() -> None:
    ok = np.array([[1, 2, 0], [3, 4, 1]], dtype=np.float64)
    assert S.check_finite(ok).dtype == np.float32
    for bad in (np.nan, np.inf, -np.inf):
        arr = ok.copy()
        arr[1, 0] = bad
        with pytest.raises(ValueError, match="NaN or infinite"):
            S.check_finite(arr)
    arr = ok.copy()
    arr[0, 1] = 1e7
    with pytest.raises(ValueError, match="absurd"):
        S.check_finite(arr)


FUNCTIONS = [
    lambda s: S.stroke3_to_stroke5(s),
    lambda s: S.stroke3_to_polylines(s),
    lambda s: S.to_absolute(s),
    lambda s: S.bbox(s),
    lambda s: S.ink_length(s),
    lambda s: S.normalise(s, 3.0),
    lambda s: S.denormalise(s, 3.0),
    lambda s: S.clip_offsets(s, 5.0),
    lambda s: S.simplify(s, 2.0),
    lambda s: S.translate(s, 1.0, 2.0),
    lambda s: S.concat(s, s),
    lambda s: S.check_finite(s),
    lambda s: S.as_stroke3(s),
]


@given(canonical_stroke3())
def test_inputs_are_never_mutated(s3: np.ndarray) -> None:
    keep = s3.copy()
    for fn in FUNCTIONS:
        fn(s3)
        np.testing.assert_array_equal(s3, keep)
    s5 = S.stroke3_to_stroke5(s3)
    keep5 = s5.copy()
    S.stroke5_to_stroke3(s5)
    S.clip_offsets(s5, 1.0)
    np.testing.assert_array_equal(s5, keep5)
    pts = S.to_absolute(s3)
    keep_pts = pts.copy()
    S.rdp(pts, 3.0)
    S.polylines_to_stroke3([pts])
    np.testing.assert_array_equal(pts, keep_pts)


def test_results_do_not_alias_inputs() -> None:
    s3 = np.array([[1, 2, 0], [3, 4, 1]], dtype=np.float32)
    for out in (S.as_stroke3(s3), S.translate(s3, 0, 0), S.normalise(s3, 1.0),
                S.clip_offsets(s3, 10.0)):
        out[0, 0] = 99
        assert s3[0, 0] == 1
