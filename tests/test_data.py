"""Data readers and writers (sketch.formats): real files in ../shared and every bad input."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from vinci_cli.errors import DataFormatError
from vinci_cli.sketch import formats as data
from vinci_cli.sketch import strokes as S
from vinci_cli.sketch.render import render_svg
from vinci_cli.sketch.shapes import seed_shape

SPLITS = {
    "aaron_sheep.npz": (7400, 300, 300),
    "omniglot.npz": (30000, 1000, 1000),
    "short_kanji.npz": (10000, 600, 500),
}


def _one_line(err: pytest.ExceptionInfo, *parts: str) -> str:
    msg = str(err.value)
    assert "\n" not in msg
    for p in parts:
        assert p in msg, f"{p!r} not in {msg!r}"
    return msg


def _listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def _save_npz(path: Path, sketches: list[np.ndarray], **extra: np.ndarray) -> Path:
    def obj(items: list[np.ndarray]) -> np.ndarray:
        arr = np.empty(len(items), dtype=object)
        arr[:] = items
        return arr

    splits = {"train": obj(sketches), "valid": obj(sketches[:1]), "test": obj(sketches[:1])}
    splits.update(extra)
    np.savez(path, **splits)
    return path


# -------------------------------------------------------------------------------------- npz


@pytest.mark.parametrize("name", sorted(SPLITS))
def test_load_npz_real_files(shared_data: Path, name: str) -> None:
    before = _listing(shared_data)
    sets = data.load_npz(shared_data / name)
    assert tuple(len(sets[k]) for k in data.NPZ_KEYS) == SPLITS[name]
    for key in data.NPZ_KEYS:
        for s in sets[key][:50]:
            assert s.dtype == np.float32 and s.ndim == 2 and s.shape[1] == 3
            assert set(np.unique(s[:, 2])) <= {0.0, 1.0}
            assert np.all(s == np.round(s)), "the files hold integer pixel offsets"
    assert _listing(shared_data) == before, "loading never writes"


def test_load_npz_synthetic_round_trip(tmp_path: Path) -> None:
    sk = [np.array([[1, 2, 0], [3, -4, 1]], dtype=np.int16),
          np.array([[5, 5, 1]], dtype=np.int16)]
    sets = data.load_npz(_save_npz(tmp_path / "d.npz", sk))
    np.testing.assert_array_equal(sets["train"][0], sk[0])
    assert len(sets["train"]) == 2 and len(sets["valid"]) == 1


def test_load_npz_missing_file(tmp_path: Path) -> None:
    with pytest.raises(DataFormatError) as err:
        data.load_npz(tmp_path / "nope.npz")
    _one_line(err, "nope.npz", "no such file")


@pytest.mark.parametrize("keep", [0.5, 0.9, 0.02])
def test_load_npz_truncated_synthetic(tmp_path: Path, keep: float) -> None:
    sk = [np.arange(300, dtype=np.int16).reshape(-1, 3) % 2 for _ in range(50)]
    full = _save_npz(tmp_path / "full.npz", sk).read_bytes()
    cut = tmp_path / "cut.npz"
    cut.write_bytes(full[: int(len(full) * keep)])
    before = _listing(tmp_path)
    with pytest.raises(DataFormatError) as err:
        data.load_npz(cut)
    _one_line(err, "cut.npz")
    assert _listing(tmp_path) == before


def test_load_npz_truncated_real_copy(shared_data: Path, tmp_path: Path) -> None:
    src = shared_data / "aaron_sheep.npz"
    cut = tmp_path / "sheep_cut.npz"
    with src.open("rb") as fh:
        cut.write_bytes(fh.read(src.stat().st_size * 2 // 3))
    with pytest.raises(DataFormatError) as err:
        data.load_npz(cut)
    _one_line(err, "sheep_cut.npz", "truncated or corrupt")


def test_load_npz_corrupt_zip(tmp_path: Path) -> None:
    bad = tmp_path / "corrupt.npz"
    bad.write_bytes(b"PK\x03\x04" + bytes(range(256)) * 8)
    with pytest.raises(DataFormatError) as err:
        data.load_npz(bad)
    _one_line(err, "corrupt.npz")
    text = tmp_path / "text.npz"
    text.write_text("just some text\n")
    with pytest.raises(DataFormatError):
        data.load_npz(text)


def test_load_npz_corrupt_member(shared_data: Path, tmp_path: Path) -> None:
    # Flip bytes in the middle of a real archive: the zip directory survives, a member fails.
    raw = bytearray((shared_data / "aaron_sheep.npz").read_bytes())
    mid = len(raw) // 2
    raw[mid : mid + 64] = b"\xff" * 64
    bad = tmp_path / "flipped.npz"
    bad.write_bytes(bytes(raw))
    with pytest.raises(DataFormatError) as err:
        data.load_npz(bad)
    _one_line(err, "flipped.npz")


def test_load_npz_missing_split(tmp_path: Path) -> None:
    p = tmp_path / "nosplit.npz"
    np.savez(p, train=np.zeros(3))
    with pytest.raises(DataFormatError) as err:
        data.load_npz(p)
    _one_line(err, "nosplit.npz", "valid", "test")


@pytest.mark.parametrize(
    ("bad", "words"),
    [
        (np.array([[1.0, np.nan, 0], [1, 1, 1]]), "NaN"),
        (np.array([[1.0, np.inf, 0], [1, 1, 1]]), "NaN or infinite"),
        (np.array([[1.0, 3e9, 0], [1, 1, 1]]), "absurd"),
        (np.zeros((4, 4)), "(N, 3)"),
        (np.array([[1.0, 1, 7], [1, 1, 1]]), "lift"),
    ],
)
def test_load_npz_bad_values(tmp_path: Path, bad: np.ndarray, words: str) -> None:
    good = np.array([[1, 2, 0], [3, 4, 1]], dtype=np.int16)
    p = _save_npz(tmp_path / "bad.npz", [good, good, bad])
    with pytest.raises(DataFormatError) as err:
        data.load_npz(p)
    _one_line(err, "bad.npz", "'train'", "sketch 2", words)


# ----------------------------------------------------------------------------------- ndjson


def _ndjson_line(word: str = "cat", drawing: object = None, **extra: object) -> str:
    drawing = drawing if drawing is not None else [[[10, 20, 30], [5, 5, 15]], [[0, 0], [0, 40]]]
    return json.dumps({"word": word, "countrycode": "FR", "recognized": True,
                       "key_id": "123", "drawing": drawing, **extra})


def test_read_ndjson(tmp_path: Path) -> None:
    p = tmp_path / "cats.ndjson"
    p.write_text("\n".join([_ndjson_line(), "", _ndjson_line("dog")]) + "\n")
    recs = data.read_ndjson(p)
    assert [r.meta["word"] for r in recs] == ["cat", "dog"]
    assert recs[0].meta["countrycode"] == "FR" and recs[0].meta["recognized"] is True
    assert recs[0].meta["key_id"] == "123" and recs[0].n_seed == 0
    lines = S.stroke3_to_polylines(recs[0].strokes)
    np.testing.assert_array_equal(lines[0], [[10, 5], [20, 5], [30, 15]])
    np.testing.assert_array_equal(lines[1], [[0, 0], [0, 40]])
    assert len(data.read_ndjson(p, limit=1)) == 1


def test_read_ndjson_raw_format_with_times(tmp_path: Path) -> None:
    p = tmp_path / "raw.ndjson"
    p.write_text(_ndjson_line(drawing=[[[1, 2], [3, 4], [0, 16]]]) + "\n")
    np.testing.assert_array_equal(S.to_absolute(data.read_ndjson(p)[0].strokes), [[1, 3], [2, 4]])


@pytest.mark.parametrize(
    ("line", "words"),
    [
        ("{not json", "not JSON"),
        ('{"word": "cat"}', "drawing"),
        ('[1, 2, 3]', "JSON object"),
        (_ndjson_line(drawing=[[[1, 2], [3]]]), "equal length"),
        (_ndjson_line(drawing=[[["a"], [1]]]), "numbers"),
        (_ndjson_line(drawing=[[[1, 2]]]), "[xs, ys]"),
        (_ndjson_line().replace("[10, 20, 30]", "[10, NaN, 30]"), "NaN"),
        (_ndjson_line().replace("[10, 20, 30]", "[10, Infinity, 30]"), "infinite"),
        (_ndjson_line().replace("[10, 20, 30]", "[10, 1e12, 30]"), "absurd"),
    ],
)
def test_read_ndjson_bad_line_names_file_and_line(tmp_path: Path, line: str, words: str) -> None:
    p = tmp_path / "bad.ndjson"
    p.write_text("\n".join([_ndjson_line(), _ndjson_line(), line, _ndjson_line()]) + "\n")
    with pytest.raises(DataFormatError) as err:
        data.read_ndjson(p)
    _one_line(err, "bad.ndjson", "line 3", words)


def test_read_ndjson_missing_empty_binary(tmp_path: Path) -> None:
    with pytest.raises(DataFormatError) as err:
        data.read_ndjson(tmp_path / "gone.ndjson")
    _one_line(err, "gone.ndjson", "no such file")
    (tmp_path / "empty.ndjson").write_text("\n\n")
    with pytest.raises(DataFormatError, match="no drawings"):
        data.read_ndjson(tmp_path / "empty.ndjson")
    (tmp_path / "bin.ndjson").write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(DataFormatError, match=r"bin\.ndjson"):
        data.read_ndjson(tmp_path / "bin.ndjson")
    with pytest.raises(DataFormatError, match="not a regular file"):
        data.read_ndjson(tmp_path)


# ------------------------------------------------------------------------------ sketch JSON


def test_sketch_record_is_frozen_and_owns_its_strokes() -> None:
    src = np.array([[1, 2, 0], [3, 4, 1]], dtype=np.float64)
    rec = data.SketchRecord(src, 1, {"word": "x"})
    src[0, 0] = 99
    assert rec.strokes[0, 0] == 1 and rec.strokes.dtype == np.float32
    with pytest.raises(ValueError):
        rec.strokes[0, 0] = 5
    with pytest.raises(dataclasses.FrozenInstanceError):
        rec.n_seed = 0  # type: ignore[misc]
    with pytest.raises(TypeError):
        rec.meta["word"] = "y"  # type: ignore[index]
    with pytest.raises(ValueError):
        data.SketchRecord(src, 3)
    assert rec == data.SketchRecord(rec.strokes, 1, {"word": "x"})
    assert rec != data.SketchRecord(rec.strokes, 0, {"word": "x"})
    assert rec != data.SketchRecord(rec.strokes[:1], 1, {"word": "x"})


def test_sketch_json_round_trip(tmp_path: Path) -> None:
    circle = seed_shape("circle")
    one = data.SketchRecord(circle, 10, {"seed_shape": "circle", "temperature": 0.25,
                                         "np": np.float32(0.5)})
    p = data.write_sketches_json(tmp_path / "one.json", [one])
    obj = json.loads(p.read_text())
    assert isinstance(obj, dict) and obj["n_seed"] == 10 and obj["seed_shape"] == "circle"
    (back,) = data.read_sketches(p)
    np.testing.assert_array_equal(back.strokes, circle)  # float32 exact
    assert back.n_seed == 10 and dict(back.meta) == {"seed_shape": "circle",
                                                     "temperature": 0.25, "np": 0.5}
    two = data.write_sketches_json(tmp_path / "two.json", [one, data.SketchRecord(circle)])
    assert isinstance(json.loads(two.read_text()), list)
    assert [r.n_seed for r in data.read_sketches(two)] == [10, 0]
    assert _listing(tmp_path) == ["one.json", "two.json"], "no temp files left behind"


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("{oops", "not a sketch JSON"),
        ("[]", "empty list"),
        ('{"n_seed": 0}', "no 'strokes'"),
        ('{"strokes": [[1, 2]]}', "[dx, dy, lift]"),
        ('{"strokes": [[1, 2, 0]], "n_seed": 5}', "n_seed"),
        ('{"strokes": [[1, 2, 0]], "n_seed": true}', "n_seed"),
        ('{"strokes": [[1, NaN, 0]]}', "NaN"),
        ('{"strokes": [[1, Infinity, 0]]}', "Infinity"),
        ('{"strokes": [[1, 1e300, 0]]}', "absurd"),
        ('{"strokes": [[1, 2, 0.5]]}', "lift"),
        ('[{"strokes": [[1, 2, 1]]}, 7]', "sketch 1"),
    ],
)
def test_read_sketches_bad(tmp_path: Path, text: str, words: str) -> None:
    p = tmp_path / "bad.json"
    p.write_text(text)
    with pytest.raises(DataFormatError) as err:
        data.read_sketches(p)
    _one_line(err, "bad.json", words)


# ------------------------------------------------------------------------------- SVG seeds


def _svg(body: str) -> str:
    return f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 100 100">{body}</svg>'


def test_svg_path_commands_absolute_and_relative() -> None:
    lines = data.parse_svg_path("M10,10 L20,10 h10 v10 H10 V15 z m5,5 l5,0 l0,5")
    np.testing.assert_array_equal(lines[0], [[10, 10], [20, 10], [30, 10], [30, 20], [10, 20],
                                             [10, 15], [10, 10]])
    np.testing.assert_array_equal(lines[1], [[15, 15], [20, 15], [20, 20]])
    # Implicit line-tos after a move, numbers packed without separators.
    np.testing.assert_array_equal(data.parse_svg_path("m1-2 3 4-5.5.5")[0],
                                  [[1, -2], [4, 2], [-1.5, 2.5]])


def test_svg_curves_are_flattened() -> None:
    (cubic,) = data.parse_svg_path("M0 0 C0 10 30 10 30 0")
    assert len(cubic) == data.CURVE_SEGMENTS + 1
    np.testing.assert_allclose(cubic[[0, -1]], [[0, 0], [30, 0]])
    np.testing.assert_allclose(cubic[len(cubic) // 2], [15, 7.5])  # B(1/2) of this cubic
    (rel,) = data.parse_svg_path("M10 10 c0 10 30 10 30 0 s30 -10 30 0")
    np.testing.assert_allclose(rel[[0, 12, -1]], [[10, 10], [40, 10], [70, 10]])
    (quad,) = data.parse_svg_path("M0 0 Q10 20 20 0 t20 0")
    np.testing.assert_allclose(quad[data.CURVE_SEGMENTS // 2], [10, 10])
    np.testing.assert_allclose(quad[-1], [40, 0])
    (qrel,) = data.parse_svg_path("M5 5 q10 20 20 0")
    np.testing.assert_allclose(qrel[[0, -1]], [[5, 5], [25, 5]])


def test_read_svg_elements(tmp_path: Path) -> None:
    p = tmp_path / "seed.svg"
    p.write_text(_svg('<g><path d="M0 0 L10 0"/></g><polyline points="0,5 10,5 10,15"/>'
                      '<polygon points="20 20, 30 20, 25 30"/><line x1="1" y1="2" x2="3" y2="4"/>'
                      '<circle cx="5" cy="5" r="3"/>'))
    rec = data.read_svg(p)
    lines = S.stroke3_to_polylines(rec.strokes)
    assert len(lines) == 4
    np.testing.assert_array_equal(lines[2], [[20, 20], [30, 20], [25, 30], [20, 20]])
    np.testing.assert_array_equal(lines[3], [[1, 2], [3, 4]])


def test_read_svg_reads_what_render_svg_writes(tmp_path: Path) -> None:
    s = seed_shape("parallel-lines")
    p = tmp_path / "pl.svg"
    p.write_text(render_svg(s))
    back = data.read_svg(p).strokes
    np.testing.assert_allclose(S.to_absolute(back), S.to_absolute(s), atol=0.01)
    np.testing.assert_array_equal(back[:, 2], s[:, 2])


@pytest.mark.parametrize(
    ("text", "words"),
    [
        (_svg('<rect x="1" y="1" width="5" height="5"/>'), "no usable"),
        (_svg(""), "no usable"),
        ("not xml at all", "not an XML"),
        ("<html><path d='M0 0 L1 1'/></html>", "not <svg>"),
        (_svg('<path d="M0 0 A5 5 0 0 1 10 10"/>'), "arc"),
        (_svg('<path d="L0 0 1 1 2"/>'), "numbers"),
        (_svg('<path d="M0 0 L1 1 X"/>'), "unexpected"),
        (_svg('<g transform="scale(2)"><path d="M0 0 L1 1"/></g>'), "transform"),
        (_svg('<path d="M0 0 L1e9 1"/>'), "absurd"),
        (_svg('<polyline points="1 2 3"/>'), "odd number"),
    ],
)
def test_read_svg_bad(tmp_path: Path, text: str, words: str) -> None:
    p = tmp_path / "bad.svg"
    p.write_text(text)
    with pytest.raises(DataFormatError) as err:
        data.read_svg(p)
    _one_line(err, "bad.svg", words)


# ------------------------------------------------------------------------------- seed files


def test_read_seed_file_by_suffix_and_content(tmp_path: Path) -> None:
    circle = seed_shape("circle")
    js = data.write_sketches_json(tmp_path / "s.json", [data.SketchRecord(circle, 3),
                                                        data.SketchRecord(circle[:5])])
    rec = data.read_seed_file(js)
    assert rec.n_seed == len(circle), "the whole seed drawing is the seed"
    np.testing.assert_array_equal(rec.strokes, circle)
    nd = tmp_path / "s.ndjson"
    nd.write_text(_ndjson_line() + "\n" + _ndjson_line("dog") + "\n")
    assert data.read_seed_file(nd).meta["word"] == "cat"
    sv = tmp_path / "s.svg"
    sv.write_text(_svg('<path d="M0 0 L10 0"/>'))
    assert len(data.read_seed_file(sv).strokes) == 2
    # Unknown suffixes are refused, whatever the content: no reader is picked by sniffing.
    for src, name in ((sv, "a.txt"), (js, "b.dat"), (nd, "c.log"), (sv, "noext")):
        shutil.copy(src, tmp_path / name)
        with pytest.raises(DataFormatError) as err:
            data.read_seed_file(tmp_path / name)
        _one_line(err, name, "unknown seed format", ".json, .ndjson, .svg, .npz")
    (tmp_path / "d.bin").write_bytes(b"\x00\x01binary")
    with pytest.raises(DataFormatError) as err:
        data.read_seed_file(tmp_path / "d.bin")
    _one_line(err, "d.bin", ".json, .ndjson, .svg")
    with pytest.raises(DataFormatError, match="no such file"):
        data.read_seed_file(tmp_path / "missing.svg")
    (tmp_path / "empty.json").write_text('{"strokes": []}')
    with pytest.raises(DataFormatError, match="empty"):
        data.read_seed_file(tmp_path / "empty.json")


def test_read_seed_file_npz(tmp_path: Path, shared_data: Path) -> None:
    rec = data.read_seed_file(shared_data / "aaron_sheep.npz")
    first = data.load_npz(shared_data / "aaron_sheep.npz")["test"][0]
    np.testing.assert_array_equal(rec.strokes, first)
    assert rec.n_seed == len(first) and rec.meta["split"] == "test"
    # A zip under another name is not routed to the npz loader.
    shutil.copy(shared_data / "aaron_sheep.npz", tmp_path / "sheep.bin")
    with pytest.raises(DataFormatError) as err:
        data.read_seed_file(tmp_path / "sheep.bin")
    _one_line(err, "sheep.bin", "unknown seed format '.bin'")
