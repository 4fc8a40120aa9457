"""`vinci draw` end to end through CliRunner: every output format and every bad input."""

from __future__ import annotations

import json
import re
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from vinci_cli.cli import app
from vinci_cli.sketch import strokes as S
from vinci_cli.sketch.formats import SketchRecord, read_sketches, write_sketches_json
from vinci_cli.sketch.shapes import seed_shape, seed_shape_names

SVG = "{http://www.w3.org/2000/svg}"


@pytest.fixture(autouse=True)
def _seed_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    """These tests check the seed drawing itself: no embedded model continues it here
    (continuation by models and agents: tests/test_cli_draw_models.py)."""
    from vinci_cli.model import store

    monkeypatch.setattr(store, "default_available", lambda: False)


def _ok(runner: CliRunner, *args: str) -> str:
    result = runner.invoke(app, list(args))
    assert result.exit_code == 0, result.stderr + result.stdout
    return result.stdout


def _fails(runner: CliRunner, code: int, *args: str) -> str:
    """Run a failing command; return its one stderr line (no traceback)."""
    result = runner.invoke(app, list(args))
    assert result.exit_code == code, (result.exit_code, result.stdout, result.stderr)
    err = result.stderr.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err and err.startswith("error:")
    assert result.stdout == ""
    return err


# ------------------------------------------------------------------------------ the formats


def test_draw_circle_svg(runner: CliRunner, tmp_path: Path) -> None:
    out = tmp_path / "sub" / "out.svg"
    stdout = _ok(runner, "draw", "--seed-shape", "circle", "-o", str(out))
    assert str(out) in stdout
    root = ElementTree.parse(out).getroot()
    (path,) = root.findall(f"{SVG}path")
    pts = np.array([[float(a), float(b)]
                    for a, b in re.findall(r"[ML]([-\d.]+),([-\d.]+)", path.get("d"))])
    assert len(pts) > 30
    np.testing.assert_allclose(np.hypot(pts[:, 0], pts[:, 1]), 50.0, atol=0.02)


def test_draw_png_options(runner: CliRunner, tmp_path: Path) -> None:
    out = tmp_path / "out.png"
    _ok(runner, "draw", "--seed-shape", "square", "-o", str(out), "--png-size", "128",
        "--line-width", "4", "--border", "8", "--plain")
    img = np.asarray(Image.open(out).convert("L"))
    assert img.shape == (128, 128)
    rows, _ = np.nonzero(img < 128)
    assert abs(rows.min() - 8) <= 3
    assert img[64, 64] == 255


def test_draw_grid_gif_json(runner: CliRunner, tmp_path: Path) -> None:
    png = tmp_path / "grid.png"
    _ok(runner, "draw", "--seed-shape", "egg", "-n", "4", "-o", str(png), "--png-size", "64")
    assert Image.open(png).size == (128, 128)
    gif = tmp_path / "lines.gif"
    _ok(runner, "draw", "--seed-shape", "parallel-lines", "-o", str(gif))
    assert Image.open(gif).n_frames == 2
    js = tmp_path / "one.json"
    _ok(runner, "draw", "--seed-shape", "zigzag", "-o", str(js))
    obj = json.loads(js.read_text())
    assert obj["seed_shape"] == "zigzag" and obj["n_seed"] == len(seed_shape("zigzag"))
    np.testing.assert_array_equal(read_sketches(js)[0].strokes, seed_shape("zigzag"))
    many = tmp_path / "many.json"
    _ok(runner, "draw", "--seed-shape", "arc", "--size", "40", "--points", "9", "-n", "3",
        "-o", str(many))
    recs = read_sketches(many)
    assert len(recs) == 3 and all(len(r.strokes) == 9 for r in recs)
    assert S.bbox(recs[0].strokes).width == pytest.approx(40.0)


@pytest.mark.parametrize("name", seed_shape_names())
def test_draw_knows_every_seed_shape(runner: CliRunner, tmp_path: Path, name: str) -> None:
    out = tmp_path / f"{name}.json"
    _ok(runner, "draw", "--seed-shape", name, "-o", str(out))
    np.testing.assert_array_equal(read_sketches(out)[0].strokes, seed_shape(name))


def test_draw_from_seed_files(runner: CliRunner, tmp_path: Path) -> None:
    src = write_sketches_json(tmp_path / "seed.json", [SketchRecord(seed_shape("spiral"))])
    out = tmp_path / "again.json"
    _ok(runner, "draw", "--seed-file", str(src), "-o", str(out))
    rec = read_sketches(out)[0]
    np.testing.assert_array_equal(rec.strokes, seed_shape("spiral"))
    assert rec.meta["seed_file"] == str(src) and rec.n_seed == len(rec.strokes)
    svg = tmp_path / "seed.svg"
    _ok(runner, "draw", "--seed-shape", "triangle", "-o", str(svg))
    _ok(runner, "draw", "--seed-file", str(svg), "-o", str(tmp_path / "from_svg.json"))
    back = read_sketches(tmp_path / "from_svg.json")[0].strokes
    np.testing.assert_allclose(S.to_absolute(back), S.to_absolute(seed_shape("triangle")),
                               atol=0.01)
    nd = tmp_path / "cat.ndjson"
    nd.write_text(json.dumps({"word": "cat", "drawing": [[[0, 10, 20], [0, 5, 0]]]}) + "\n")
    _ok(runner, "draw", "--seed-file", str(nd), "-o", str(tmp_path / "cat.png"))


def test_draw_from_npz_seed(runner: CliRunner, tmp_path: Path, shared_data: Path) -> None:
    out = tmp_path / "sheep.svg"
    _ok(runner, "draw", "--seed-file", str(shared_data / "aaron_sheep.npz"), "-o", str(out))
    assert ElementTree.parse(out).getroot().findall(f"{SVG}path")


# ------------------------------------------------------------------------------- bad usage


def test_unknown_seed_shape_lists_names(runner: CliRunner, tmp_path: Path) -> None:
    out = tmp_path / "x.png"
    err = _fails(runner, 2, "draw", "--seed-shape", "circel", "-o", str(out))
    assert "circel" in err and all(n in err for n in seed_shape_names())
    assert not out.exists()


def test_output_suffix_is_checked_first(runner: CliRunner, tmp_path: Path) -> None:
    # The shape name is wrong too, but the output is checked before any work.
    err = _fails(runner, 2, "draw", "--seed-shape", "nonsense", "-o", str(tmp_path / "x.bmp"))
    assert "x.bmp" in err and ".svg, .png, .gif, .json" in err
    err = _fails(runner, 2, "draw", "--seed-file", str(tmp_path / "missing.json"),
                 "-o", str(tmp_path / "x"))
    assert "no suffix" in err


def test_seed_options_exclusive_and_required(runner: CliRunner, tmp_path: Path) -> None:
    src = write_sketches_json(tmp_path / "s.json", [SketchRecord(seed_shape("line"))])
    out = str(tmp_path / "x.png")
    err = _fails(runner, 2, "draw", "--seed-shape", "circle", "--seed-file", str(src), "-o", out)
    assert "--seed-shape" in err and "--seed-file" in err
    assert "--seed-shape" in _fails(runner, 1, "draw", "-o", out)  # blank page, no model
    assert "--size" in _fails(runner, 2, "draw", "--seed-file", str(src), "--size", "5",
                              "-o", out)


@pytest.mark.parametrize(
    ("opts", "words"),
    [
        (["--line-width", "0"], "line width"),
        (["--png-size", "8"], "size"),
        (["--color", "notacolour"], "colour"),
        (["--size", "-3"], "size"),
        (["--points", "1"], "points"),
        (["-n", "0"], "--count"),
    ],
)
def test_bad_option_values(runner: CliRunner, tmp_path: Path, opts: list[str], words: str
                           ) -> None:
    out = tmp_path / "x.png"
    err = _fails(runner, 2, "draw", "--seed-shape", "circle", "-o", str(out), *opts)
    assert words in err
    assert not out.exists()


def _npz(tmp_path: Path) -> bytes:
    sk = np.empty(20, dtype=object)
    sk[:] = [np.array([[1, 2, 0], [3, 4, 1]] * 20, dtype=np.int16)] * 20
    np.savez(tmp_path / "good.npz", train=sk, valid=sk, test=sk)
    return (tmp_path / "good.npz").read_bytes()


def _bad_inputs(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    """Every bad input named in issue 2, as a seed file, with a word its error must hold."""
    raw = _npz(tmp_path)
    files = {
        "missing": (tmp_path / "missing.json", "no such file"),
        "truncated_npz": (tmp_path / "cut.npz", "truncated or corrupt"),
        "corrupt_zip": (tmp_path / "corrupt.npz", "truncated or corrupt"),
        "ndjson_not_json": (tmp_path / "bad.ndjson", "line 2"),
        "nan": (tmp_path / "nan.json", "NaN"),
        "inf_ndjson": (tmp_path / "inf.ndjson", "infinite"),
        "absurd": (tmp_path / "absurd.json", "absurd"),
        "no_paths_svg": (tmp_path / "empty.svg", "no usable"),
        "wrong_shape": (tmp_path / "shape.json", "[dx, dy, lift]"),
    }
    files["truncated_npz"][0].write_bytes(raw[: len(raw) // 2])
    files["corrupt_zip"][0].write_bytes(b"PK\x03\x04" + b"\x00garbage" * 100)
    files["ndjson_not_json"][0].write_text('\n{"word": "cat", "drawing": [[[1, 2], [3\n')
    files["nan"][0].write_text('{"strokes": [[1, NaN, 0], [2, 2, 1]]}')
    files["inf_ndjson"][0].write_text('{"drawing": [[[1, Infinity], [3, 4]]]}\n')
    files["absurd"][0].write_text('{"strokes": [[1, 2, 0], [1e9, 2, 1]]}')
    files["no_paths_svg"][0].write_text('<svg xmlns="http://www.w3.org/2000/svg"><rect/></svg>')
    files["wrong_shape"][0].write_text('{"strokes": [[1, 2, 0, 4]]}')
    return files


@pytest.mark.parametrize("case", ["missing", "truncated_npz", "corrupt_zip", "ndjson_not_json",
                                  "nan", "inf_ndjson", "absurd", "no_paths_svg", "wrong_shape"])
def test_bad_seed_files_exit_2_one_line(runner: CliRunner, tmp_path: Path, case: str) -> None:
    path, words = _bad_inputs(tmp_path)[case]
    out = tmp_path / "out.png"
    before = sorted(p.name for p in tmp_path.iterdir())
    err = _fails(runner, 2, "draw", "--seed-file", str(path), "-o", str(out))
    assert path.name in err and words in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == before, "nothing written"


def test_verbose_shows_the_traceback(runner: CliRunner, tmp_path: Path) -> None:
    path, _ = _bad_inputs(tmp_path)["truncated_npz"]
    result = runner.invoke(app, ["--verbose", "draw", "--seed-file", str(path),
                                 "-o", str(tmp_path / "o.svg")])
    assert result.exit_code == 2
    assert "Traceback" in result.stderr and "DataFormatError" in result.stderr
    assert "cut.npz" in result.stderr.strip().splitlines()[-1]
