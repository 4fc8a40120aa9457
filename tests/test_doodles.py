"""Vinci's procedural doodle data set: determinism, validity, structure."""

from __future__ import annotations

import numpy as np
import pytest

from vinci_cli.sketch import strokes as S
from vinci_cli.sketch.doodles import CLASSES, doodle_dataset, make_doodles


def test_at_least_eight_classes() -> None:
    assert len(CLASSES) >= 8
    assert {"face", "sun", "flower", "house", "fish", "tree", "car", "cat"} <= set(CLASSES)


def test_same_seed_same_doodles_other_seed_differs() -> None:
    a = make_doodles(30, np.random.default_rng(5))
    b = make_doodles(30, np.random.default_rng(5))
    c = make_doodles(30, np.random.default_rng(6))
    assert np.array_equal(a.labels, b.labels)
    assert all(np.array_equal(x, y) for x, y in zip(a.sketches, b.sketches, strict=True))
    assert not all(
        len(x) == len(y) and np.array_equal(x, y)
        for x, y in zip(a.sketches, c.sketches, strict=True)
    )


@pytest.mark.parametrize("name", list(CLASSES))
def test_every_class_is_canonical_stroke3(name: str) -> None:
    d = make_doodles(12, np.random.default_rng(1), classes=[name])
    assert set(d.labels.tolist()) == {list(CLASSES).index(name)}
    for s in d.sketches:
        assert s.dtype == np.float32 and s.ndim == 2 and s.shape[1] == 3
        assert np.all(np.isfinite(s))
        assert np.array_equal(s, np.round(s)), "integer pixels, as the sketch-rnn data"
        assert set(np.unique(s[:, 2]).tolist()) <= {0.0, 1.0}
        assert s[-1, 2] == 1.0, "a canonical sketch ends with the pen lifted"
        box = S.bbox(s)
        assert 40 <= max(box.width, box.height) <= 400, "doodle-sized, in pixels"
        # Every pen-down run draws a real line: at least two distinct points.
        for line in S.stroke3_to_polylines(s):
            assert len(line) >= 2
        # Centred like the seed shapes: the origin lies inside the bounding box.
        assert box.min_x <= 0 <= box.max_x and box.min_y <= 0 <= box.max_y


def test_circle_classes_start_with_a_closed_loop() -> None:
    """Faces, suns, cats start with a loop that returns near its start (continuing a circle)."""
    d = make_doodles(20, np.random.default_rng(2), classes=["face", "sun", "cat"])
    for s in d.sketches:
        first = S.stroke3_to_polylines(s)[0]
        span = np.ptp(first, axis=0).max()
        assert np.hypot(*(first[-1] - first[0])) < 0.35 * span


def test_unknown_class_and_negative_n_are_value_errors() -> None:
    with pytest.raises(ValueError, match="unknown doodle class"):
        make_doodles(3, np.random.default_rng(0), classes=["unicorn"])
    with pytest.raises(ValueError):
        make_doodles(-1, np.random.default_rng(0))


def test_dataset_has_npz_structure(tmp_path) -> None:
    d = doodle_dataset(20, 5, 4, seed=3)
    for split, n in (("train", 20), ("valid", 5), ("test", 4)):
        assert d[split].dtype == object and d[split].shape == (n,)
        assert all(x.dtype == np.int16 and x.shape[1] == 3 for x in d[split])
        assert d[f"{split}_labels"].shape == (n,)
    # Round trip through the sketch-rnn .npz reader.
    from vinci_cli.sketch.formats import load_npz

    np.savez(tmp_path / "d.npz", train=d["train"], valid=d["valid"], test=d["test"])
    back = load_npz(tmp_path / "d.npz")
    assert all(np.array_equal(a, b) for a, b in zip(back["train"], d["train"], strict=True))
    again = doodle_dataset(20, 5, 4, seed=3)
    assert all(np.array_equal(a, b) for a, b in zip(again["valid"], d["valid"], strict=True))
    assert np.array_equal(again["test_labels"], d["test_labels"])
