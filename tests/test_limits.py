"""Data never runs code and every size is bounded (vinci_cli.limits, sketch.formats, render).

Each case asserts the typed error (or exit code), its one line naming the file or option, the
limit's variable, and that the files already there are unchanged.
"""

from __future__ import annotations

import json
import os
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from vinci_cli import limits
from vinci_cli.cli import app
from vinci_cli.errors import DataFormatError, InputError, ModelFormatError, VinciError
from vinci_cli.model.sketch_rnn_js import read_gen_json
from vinci_cli.rl.config import file_layer
from vinci_cli.sketch import formats
from vinci_cli.sketch.render import write_sketches
from vinci_cli.sketch.shapes import seed_shape

GOOD = np.array([[1, 2, 0], [3, 4, 1]], dtype=np.int16)


def _one_line(exc: BaseException, *parts: str) -> str:
    msg = str(exc)
    assert "\n" not in msg and msg
    for p in parts:
        assert p in msg, f"{p!r} not in {msg!r}"
    return msg


def _objects(items: list) -> np.ndarray:
    arr = np.empty(len(items), dtype=object)
    arr[:] = items
    return arr


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def _cli(runner: CliRunner, code: int, *args: str) -> str:
    """Run a failing command: exit ``code``, one stderr line, no traceback; that line."""
    result = runner.invoke(app, list(args))
    assert result.exit_code == code, (result.exit_code, result.stdout, result.stderr)
    err = result.stderr.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


# ------------------------------------------------------------------------ data never runs code


class _Evil:
    """Pickles as a call of ``os.system`` (what a hostile .npz would hold)."""

    def __init__(self, cmd: str) -> None:
        self.cmd = cmd

    def __reduce__(self) -> tuple:
        return (os.system, (self.cmd,))


class _Eval:
    def __reduce__(self) -> tuple:
        return (eval, ("__import__('pathlib').Path('EVAL_RAN').touch()",))


def _evil_npz(path: Path, marker: Path, where: str = "test") -> Path:
    splits = {k: _objects([GOOD]) for k in formats.NPZ_KEYS}
    splits[where] = _objects([GOOD, _Evil(f"touch {marker}")])
    np.savez(path, **splits)
    return path


@pytest.mark.parametrize("where", ["train", "test"])
def test_npz_pickle_that_runs_code_is_refused(tmp_path: Path, where: str) -> None:
    marker = tmp_path / "PWNED"
    bad = _evil_npz(tmp_path / "evil.npz", marker, where)
    # The file really is a code-running pickle: numpy's own loader would run it.
    with np.load(bad, allow_pickle=True) as z:
        z[where]
    assert marker.exists()
    marker.unlink()
    before = _snapshot(tmp_path)
    with pytest.raises(DataFormatError) as err:
        formats.load_npz(bad)
    _one_line(err.value, "evil.npz", "refused", "system")
    with pytest.raises(DataFormatError):
        formats.read_seed_file(bad)
    assert not marker.exists(), "the pickle ran"
    assert _snapshot(tmp_path) == before


def test_npz_eval_pickle_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    splits = {k: _objects([GOOD]) for k in formats.NPZ_KEYS}
    splits["valid"] = _objects([_Eval()])
    np.savez(tmp_path / "eval.npz", **splits)
    with pytest.raises(DataFormatError) as err:
        formats.load_npz(tmp_path / "eval.npz")
    _one_line(err.value, "eval.npz", "refused", "eval")
    assert not (tmp_path / "EVAL_RAN").exists()


def test_cli_draw_evil_npz_exits_2_and_runs_nothing(runner: CliRunner, tmp_path: Path) -> None:
    marker = tmp_path / "PWNED"
    bad = _evil_npz(tmp_path / "evil.npz", marker)
    out = tmp_path / "out.png"
    out.write_bytes(b"old picture")
    before = _snapshot(tmp_path)
    err = _cli(runner, 2, "draw", "--seed-file", str(bad), "-o", str(out))
    assert "evil.npz" in err and "refused" in err
    assert not marker.exists() and _snapshot(tmp_path) == before


def test_npz_shared_references_cannot_amplify(tmp_path: Path) -> None:
    # One 6 kB array referenced 2,000 times pickles to ~10 kB and would unpack to 12 MB.
    big = np.zeros((1000, 3), dtype=np.int16)
    splits = {k: _objects([GOOD]) for k in formats.NPZ_KEYS}
    splits["train"] = _objects([big] * 2000)
    np.savez(tmp_path / "amp.npz", **splits)
    with pytest.raises(DataFormatError) as err:
        formats.load_npz(tmp_path / "amp.npz")
    _one_line(err.value, "amp.npz", "'train'", "shared references")


def test_npz_arrays_of_arrays_only(tmp_path: Path) -> None:
    splits = {k: _objects([GOOD]) for k in formats.NPZ_KEYS}
    splits["test"] = _objects([GOOD, [[1, 2, 0]]])  # a list, not an array
    np.savez(tmp_path / "list.npz", **splits)
    with pytest.raises(DataFormatError) as err:
        formats.load_npz(tmp_path / "list.npz")
    _one_line(err.value, "list.npz", "'test' sketch 1", "not a numeric array")
    splits["test"] = np.zeros((2, 3), dtype=np.int16)  # numeric, not an object array
    np.savez(tmp_path / "flat.npz", **splits)
    with pytest.raises(DataFormatError) as err:
        formats.load_npz(tmp_path / "flat.npz")
    _one_line(err.value, "flat.npz", "'test'", "1-D")


def test_npz_real_file_still_loads_like_numpy(shared_data: Path) -> None:
    src = shared_data / "short_kanji.npz"
    ours = formats.load_npz(src)
    with np.load(src, allow_pickle=True, encoding="latin1") as z:
        for key in formats.NPZ_KEYS:
            assert len(ours[key]) == len(z[key])
            np.testing.assert_array_equal(ours[key][-1], z[key][-1].astype(np.float32))


@pytest.mark.parametrize("name", ["seed.bin", "seed", "seed.txt", "seed.zip"])
def test_unknown_seed_suffix_is_refused_not_sniffed(tmp_path: Path, name: str) -> None:
    marker = tmp_path / "PWNED"
    src = _evil_npz(tmp_path / "evil.npz", marker)
    target = tmp_path / name
    target.write_bytes(src.read_bytes())  # starts with PK: once routed to the npz loader
    with pytest.raises(DataFormatError) as err:
        formats.read_seed_file(target)
    _one_line(err.value, name, "unknown seed format", ".json, .ndjson, .svg, .npz")
    assert not marker.exists()


# ------------------------------------------------------------------------------- the limits


def test_limits_come_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    assert limits.current() == limits.Limits()
    monkeypatch.setenv("VINCI_MAX_ROWS", "1_000")
    monkeypatch.setenv("VINCI_MAX_SEED_SIZE", "2e4")
    assert limits.current().sketch_rows == 1000 and limits.current().seed_size == 2e4
    assert set(limits.ENV) == {f for f in limits.Limits.__dataclass_fields__}
    for bad in ("abc", "0", "-5", "1.5", "nan"):
        monkeypatch.setenv("VINCI_MAX_ROWS", bad)
        with pytest.raises(InputError) as err:
            limits.current()
        _one_line(err.value, "VINCI_MAX_ROWS", "positive integer")


def test_json_depth_ignores_brackets_in_strings() -> None:
    assert limits.json_depth(b'{"a": [1, {"b": "[[[[{{"}]}') == 3
    assert limits.json_depth(b'["\\"[[", "\\\\", [[]]]') == 3
    assert limits.json_depth(b"[" * 100_000) == 100_000
    assert limits.json_depth(b"42") == 0


def _rows_json(n: int) -> str:
    return json.dumps({"strokes": [[1, 0, 0]] * (n - 1) + [[1, 0, 1]]})


def test_rows_per_sketch_every_reader(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("VINCI_MAX_ROWS", "50")
    (tmp_path / "ok.json").write_text(_rows_json(50))
    assert len(formats.read_sketches(tmp_path / "ok.json")[0].strokes) == 50
    (tmp_path / "long.json").write_text(_rows_json(51))
    (tmp_path / "long.ndjson").write_text(
        json.dumps({"drawing": [[list(range(30)), list(range(30))]] * 2}) + "\n")
    (tmp_path / "long.svg").write_text(
        '<svg xmlns="http://www.w3.org/2000/svg"><path d="M0 0 '
        + " ".join(f"L{i} {i}" for i in range(60)) + '"/></svg>')
    (tmp_path / "curves.svg").write_text(  # 5 curves flatten to 60 points
        '<svg xmlns="http://www.w3.org/2000/svg"><path d="M0 0 '
        + " ".join(f"Q{i} 5 {i} 9" for i in range(5)) + '"/></svg>')
    splits = {k: _objects([GOOD]) for k in formats.NPZ_KEYS}
    splits["valid"] = _objects([np.zeros((51, 3), dtype=np.int16)])
    np.savez(tmp_path / "long.npz", **splits)
    readers = [(formats.read_sketches, "long.json"), (formats.read_ndjson, "long.ndjson"),
               (formats.read_svg, "long.svg"), (formats.read_svg, "curves.svg"),
               (formats.load_npz, "long.npz")]
    for reader, name in readers:
        with pytest.raises(DataFormatError) as err:
            reader(tmp_path / name)
        _one_line(err.value, name, "over the limit of 50", "VINCI_MAX_ROWS")


def test_million_row_sketch_fails_fast_in_score_and_draw(runner: CliRunner,
                                                         tmp_path: Path) -> None:
    big = tmp_path / "big.json"
    big.write_text(_rows_json(1_000_000))
    before = _snapshot(tmp_path)
    for args in (["score", str(big), "--model", "default"],
                 ["draw", "--seed-file", str(big), "-o", str(tmp_path / "o.png")]):
        t0 = time.perf_counter()
        err = _cli(runner, 2, *args)
        assert time.perf_counter() - t0 < 30
        assert "big.json" in err and "1,000,000 rows" in err and "VINCI_MAX_ROWS" in err
    assert _snapshot(tmp_path) == before


def test_sketches_per_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("VINCI_MAX_SKETCHES", "3")
    one = json.loads(_rows_json(2))
    (tmp_path / "four.json").write_text(json.dumps([one] * 4))
    (tmp_path / "four.ndjson").write_text(
        "".join(json.dumps({"drawing": [[[0, 1], [0, 1]]]}) + "\n" for _ in range(4)))
    splits = {k: _objects([GOOD]) for k in formats.NPZ_KEYS}
    splits["train"] = _objects([GOOD] * 4)
    np.savez(tmp_path / "four.npz", **splits)
    for reader, name in ((formats.read_sketches, "four.json"),
                         (formats.read_ndjson, "four.ndjson"), (formats.load_npz, "four.npz")):
        with pytest.raises(DataFormatError) as err:
            reader(tmp_path / name)
        _one_line(err.value, name, "3", "VINCI_MAX_SKETCHES")
    assert len(formats.read_ndjson(tmp_path / "four.ndjson", limit=3)) == 3


DEEP = "[" * 100_000 + "]" * 100_000


def test_deep_json_is_one_line_in_every_reader(tmp_path: Path) -> None:
    (tmp_path / "deep.json").write_text(DEEP)
    (tmp_path / "deep.ndjson").write_text('{"drawing": ' + DEEP + "}\n")
    (tmp_path / "deep.gen.json").write_text(DEEP)
    cases = [(formats.read_sketches, "deep.json", DataFormatError),
             (formats.read_ndjson, "deep.ndjson", DataFormatError),
             (formats.read_seed_file, "deep.json", DataFormatError),
             (read_gen_json, "deep.gen.json", ModelFormatError)]
    for reader, name, kind in cases:
        with pytest.raises(kind) as err:
            reader(tmp_path / name)
        _one_line(err.value, name, "levels of nesting", "limit of 64",
                  "VINCI_MAX_JSON_DEPTH")


def test_deep_toml_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "deep.toml").write_text("[env]\nx = " + DEEP + "\n")
    with pytest.raises(InputError) as err:
        file_layer(tmp_path / "deep.toml")
    _one_line(err.value, "deep.toml", "nested too deeply")


def test_file_bytes_checked_before_reading(tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("VINCI_MAX_FILE_BYTES", "1000")
    pad = " " * 2000
    (tmp_path / "big.json").write_text(_rows_json(2) + pad)
    (tmp_path / "big.svg").write_text('<svg xmlns="http://www.w3.org/2000/svg"/>' + pad)
    (tmp_path / "big.gen.json").write_text("[]" + pad)
    (tmp_path / "big.toml").write_text("[env]\n" + pad)
    (tmp_path / "line.ndjson").write_text(json.dumps({"drawing": [[[0, 1], [0, 1]]]}) + pad
                                          + "\n")
    cases = [(formats.read_sketches, "big.json"), (formats.read_svg, "big.svg"),
             (read_gen_json, "big.gen.json"), (file_layer, "big.toml"),
             (formats.read_ndjson, "line.ndjson")]
    for reader, name in cases:
        with pytest.raises(InputError) as err:
            reader(tmp_path / name)
        _one_line(err.value, name, "1,000", "VINCI_MAX_FILE_BYTES")


def test_npz_bytes_checked_before_inflating(tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    # 10 MB of zeros compress to ~10 kB: the member's size is refused before it is inflated.
    zeros = _objects([np.zeros((1_700_000, 3), dtype=np.int16)])
    np.savez_compressed(tmp_path / "bomb.npz", train=zeros, valid=zeros, test=zeros)
    assert (tmp_path / "bomb.npz").stat().st_size < 200_000
    monkeypatch.setenv("VINCI_MAX_NPZ_BYTES", "1000000")
    tracemalloc.start()
    try:
        with pytest.raises(DataFormatError) as err:
            formats.load_npz(tmp_path / "bomb.npz")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    _one_line(err.value, "bomb.npz", "'train' unpacked", "VINCI_MAX_NPZ_BYTES")
    assert peak < 2_000_000, f"inflated before refusing: {peak} bytes"
    monkeypatch.setenv("VINCI_MAX_NPZ_BYTES", "1000")
    with pytest.raises(DataFormatError) as err:
        formats.load_npz(tmp_path / "bomb.npz")
    _one_line(err.value, "bomb.npz", "bytes is over the limit of 1,000 ")


def test_svg_doctype_and_tag_count(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    laughs = ('<?xml version="1.0"?><!DOCTYPE svg [<!ENTITY a "aaaaaaaaaa">'
              '<!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">]>'
              '<svg xmlns="http://www.w3.org/2000/svg"><title>&b;</title></svg>')
    (tmp_path / "laughs.svg").write_text(laughs)
    with pytest.raises(DataFormatError) as err:
        formats.read_svg(tmp_path / "laughs.svg")
    _one_line(err.value, "laughs.svg", "DOCTYPE")
    monkeypatch.setenv("VINCI_MAX_ROWS", "10")
    (tmp_path / "tags.svg").write_text('<svg xmlns="http://www.w3.org/2000/svg">'
                                       + "<g/>" * 20 + "</svg>")
    with pytest.raises(DataFormatError) as err:
        formats.read_svg(tmp_path / "tags.svg")
    _one_line(err.value, "tags.svg", "22 tags", "VINCI_MAX_ROWS")


def test_picture_pixels_checked_before_allocating(tmp_path: Path) -> None:
    out = tmp_path / "big.png"
    out.write_bytes(b"old")
    tracemalloc.start()
    try:
        with pytest.raises(InputError) as err:
            write_sketches(out, [seed_shape("circle")], size=1_000_000)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    _one_line(err.value, "big.png", "1000000x1000000", "16,777,216", "VINCI_MAX_PIXELS")
    assert peak < 5_000_000 and out.read_bytes() == b"old"
    with pytest.raises(InputError) as err:  # a grid of small cells adds up too
        write_sketches(tmp_path / "grid.svg", [seed_shape("circle")] * 400, size=1024)
    _one_line(err.value, "grid.svg", "20480x20480", "VINCI_MAX_PIXELS")
    assert not (tmp_path / "grid.svg").exists()


def test_gif_frames_are_bounded(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("VINCI_MAX_GIF_PIXELS", str(256 * 256 * 2))
    dashes = seed_shape("fragment-dots")  # many strokes: many frames
    with pytest.raises(InputError) as err:
        write_sketches(tmp_path / "a.gif", [dashes])
    _one_line(err.value, "a.gif", "frames of 256x256", "VINCI_MAX_GIF_PIXELS")
    assert not (tmp_path / "a.gif").exists()


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--seed-shape", "circle", "--png-size", "1000000"],
         ["--png-size 1000000", "1000000x1000000", "VINCI_MAX_PIXELS"]),
        (["--seed-shape", "circle", "-n", "100000", "--png-size", "2048"],
         ["-n 100000", "VINCI_MAX_PIXELS"]),
        (["--seed-shape", "circle", "--size", "1e300"],
         ["--size 1e+300", "limit of 10,000", "VINCI_MAX_SEED_SIZE"]),
        (["--seed-shape", "circle", "--points", "1000000000"],
         ["--points 1000000000", "VINCI_MAX_ROWS"]),
        (["--seed-shape", "circle", "--max-len", "1000000000"],
         ["--max-len 1000000000", "VINCI_MAX_ROWS"]),
        (["--seed-shape", "circle", "-n", "1000000000"],
         ["-n/--count 1000000000", "VINCI_MAX_SKETCHES"]),
    ],
)
def test_cli_draw_sizes_exit_2(runner: CliRunner, tmp_path: Path, args: list[str],
                               words: list[str]) -> None:
    out = tmp_path / "out.png"
    out.write_bytes(b"old picture")
    t0 = time.perf_counter()
    err = _cli(runner, 2, "draw", *args, "-o", str(out))
    assert time.perf_counter() - t0 < 10
    for w in words:
        assert w in err, err
    assert out.read_bytes() == b"old picture"


def test_seed_shape_bounds_size_and_points() -> None:
    for kwargs in ({"size": 1e300}, {"points": 10**9}):
        with pytest.raises(InputError) as err:
            seed_shape("circle", **kwargs)
        _one_line(err.value, "seed shape", "over the limit")
    assert issubclass(DataFormatError, VinciError)


@pytest.mark.parametrize(("args", "needle"), [
    (["train", "--max-strokes", str(10**12), "--episodes", "1"], "VINCI_MAX_ROWS"),
    (["train", "--episodes", str(10**12)], "VINCI_MAX_EPISODES"),
    (["torrance", "--responses", str(10**9), "--model", "default"], "VINCI_MAX_RESPONSES"),
])
def test_run_sizes_are_bounded_before_allocating(tmp_path, args, needle) -> None:
    """Strokes per episode (preallocated), episodes and responses: one line, exit 2,
    nothing written (``--max-strokes 10**12`` was a MemoryError)."""
    from typer.testing import CliRunner

    from vinci_cli.cli import app

    out = tmp_path / "out"
    flag = ["--run-dir", str(out)] if args[0] == "train" else ["-o", str(out)]
    res = CliRunner().invoke(app, [*args, *flag])
    assert res.exit_code == 2, res.output
    assert needle in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert not out.exists()
