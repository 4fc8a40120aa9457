"""Fuzzing every reader: random bytes and mutated real files (truncated, flipped, spliced).

Each case may read fine or raise one of Vinci's typed errors (a :class:`VinciError`, one
line); anything else — an IndexError, a RecursionError, a MemoryError — is a bug. Each case
has a deadline and a memory budget (tracemalloc peak). A few dozen cases per reader run in
the normal suite; ``-m slow`` (``make test-all``) runs thousands.
"""

from __future__ import annotations

import base64
import json
import random
import tempfile
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import SHARED
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from vinci_cli.cli import app
from vinci_cli.errors import VinciError
from vinci_cli.model.sketch_rnn_js import read_gen_json
from vinci_cli.rl.config import file_layer
from vinci_cli.sketch import formats
from vinci_cli.sketch.render import render_svg
from vinci_cli.sketch.shapes import seed_shape

MEMORY_BUDGET = 64 * 2**20
"""Peak bytes a case may allocate (Python and numpy allocations, via tracemalloc)."""
DEADLINE_MS = 3000


def _gen_json() -> bytes:
    # The smallest decoder: H = 1, M = 1 (3 + 6 = 9 outputs), every weight zero.
    shapes = [[1, 9], [9], [5, 4], [1, 4], [4]]
    blobs = [base64.b64encode(bytes(2 * int(np.prod(s)))).decode() for s in shapes]
    info = {"name": "tiny", "scale_factor": 10.0, "max_seq_len": 20, "mode": 2, "version": 6}
    return json.dumps([info, shapes, blobs]).encode()


def _npz() -> bytes:
    sk = [np.array([[1, 2, 0], [3, -4, 1], [5, 6, 1]], dtype=np.int16), np.zeros((2, 3), "i2")]
    with tempfile.TemporaryDirectory() as d:
        arrays = {}
        for k in formats.NPZ_KEYS:
            arrays[k] = np.empty(len(sk), dtype=object)
            arrays[k][:] = sk
        np.savez(Path(d) / "s.npz", **arrays)  # stored, not deflated: flips reach the pickle
        return (Path(d) / "s.npz").read_bytes()


def _ndjson() -> bytes:
    real = SHARED / "data" / "quickdraw-25" / "square.ndjson"
    if real.is_file():
        return b"".join(real.read_bytes().splitlines(keepends=True)[:3])
    line = {"word": "cat", "countrycode": "FR", "drawing": [[[0, 10, 20], [0, 5, 0]]]}
    return (json.dumps(line) + "\n").encode()


def _sketch_json() -> bytes:
    rec = formats.SketchRecord(seed_shape("square"), 3, {"word": "box", "info": {"a": [1]}})
    return json.dumps([rec.to_json(), rec.to_json()]).encode()


SEEDS: dict[str, bytes] = {
    ".json": _sketch_json(),
    ".ndjson": _ndjson(),
    ".svg": render_svg(seed_shape("spiral")).encode(),
    ".npz": _npz(),
    ".gen.json": _gen_json(),
    ".toml": b'[env]\nmax_strokes = 8\n\n[ddpg]\ntau = 0.01\n\n[train]\nbatch_size = 32\n',
}

READERS: dict[str, Callable[[Path], Any]] = {
    ".json": formats.read_sketches,
    ".ndjson": formats.read_ndjson,
    ".svg": formats.read_svg,
    ".npz": formats.load_npz,
    ".gen.json": read_gen_json,
    ".toml": file_layer,
}
SEED_READERS = {".json", ".ndjson", ".svg", ".npz"}  # also read through read_seed_file


@st.composite
def _mutant(draw: st.DrawFn, suffix: str) -> bytes:
    """Random bytes, or a real file truncated, with bytes flipped or inserted, or spliced."""
    seed = SEEDS[suffix]
    kind = draw(st.sampled_from(["random", "truncate", "flip", "insert", "splice"]))
    if kind == "random":
        return draw(st.binary(max_size=2000))
    data = bytearray(seed)
    if kind == "truncate":
        return bytes(data[: draw(st.integers(0, len(data)))])
    if kind == "flip":
        for _ in range(draw(st.integers(1, 8))):
            i = draw(st.integers(0, len(data) - 1))
            data[i] = draw(st.integers(0, 255))
        return bytes(data)
    if kind == "insert":
        i = draw(st.integers(0, len(data)))
        chunk = draw(st.sampled_from([b"[" * 2000, b"{", b"\x00", b"-1e309", b"999999999",
                                      b'"', b"<", b"]]", b"\xff\xfe"]))
        return bytes(data[:i]) + chunk + bytes(data[i:])
    other = SEEDS[draw(st.sampled_from(sorted(SEEDS)))]
    i, j = draw(st.integers(0, len(data))), draw(st.integers(0, len(other)))
    return bytes(data[:i]) + other[j:]


def _read_one(suffix: str, payload: bytes, seed_file: bool = False) -> None:
    """Read ``payload`` as a ``suffix`` file: it reads, or raises a VinciError (one line),
    within the memory budget."""
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"case{suffix}"
        path.write_bytes(payload)
        reader = formats.read_seed_file if seed_file else READERS[suffix]
        tracemalloc.start()
        try:
            reader(path)
        except VinciError as exc:
            msg = str(exc)
            assert msg and "\n" not in msg, msg
        finally:
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        assert peak < MEMORY_BUDGET, f"{suffix} case used {peak:,} bytes"
        assert path.read_bytes() == payload, "a reader changed its input"
        assert sorted(p.name for p in Path(d).iterdir()) == [path.name], "a reader wrote"


def _fuzz(suffix: str, examples: int, seed_file: bool = False) -> None:
    @settings(max_examples=examples, deadline=DEADLINE_MS, derandomize=examples < 100,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(payload=_mutant(suffix))
    def case(payload: bytes) -> None:
        _read_one(suffix, payload, seed_file)

    case()


@pytest.mark.parametrize("suffix", sorted(READERS))
def test_fuzz_reader(suffix: str) -> None:
    _fuzz(suffix, 30)


@pytest.mark.parametrize("suffix", sorted(SEED_READERS))
def test_fuzz_seed_file(suffix: str) -> None:
    _fuzz(suffix, 10, seed_file=True)


def test_seeds_are_valid_files() -> None:
    # The mutants start from files that read: a fuzz run over files that never parse
    # would only test the first check.
    for suffix, data in SEEDS.items():
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / f"ok{suffix}"
            path.write_bytes(data)
            assert READERS[suffix](path) is not None


@pytest.mark.slow
@pytest.mark.parametrize("suffix", sorted(READERS))
def test_fuzz_reader_long(suffix: str) -> None:
    _fuzz(suffix, 2000)


# ---------------------------------------------------------------------------- the CLI level


def _fuzzed_files(folder: Path, n: int) -> list[Path]:
    rng = random.Random(20240611)
    out = []
    for k in range(n):
        suffix = sorted(SEED_READERS)[k % len(SEED_READERS)]
        data = bytearray(SEEDS[suffix])
        if k % 3 == 0:
            data = data[: rng.randrange(len(data))]
        else:
            for _ in range(rng.randint(1, 6)):
                data[rng.randrange(len(data))] = rng.randrange(256)
        path = folder / f"f{k}{suffix}"
        path.write_bytes(bytes(data))
        out.append(path)
    return out


def _check_cli(result: Any) -> None:
    assert result.exit_code in (0, 1, 2), (result.exit_code, result.stderr)
    err = result.stderr.strip()
    assert "Traceback" not in err and len(err.splitlines()) <= 1, err


def test_cli_draw_fuzzed_seed_files(runner: CliRunner, tmp_path: Path,
                                    monkeypatch: pytest.MonkeyPatch) -> None:
    from vinci_cli.model import store

    monkeypatch.setattr(store, "default_available", lambda: False)  # the seed alone: fast
    for path in _fuzzed_files(tmp_path, 8):
        data = path.read_bytes()
        out = tmp_path / f"{path.name}.png"
        result = runner.invoke(app, ["draw", "--seed-file", str(path), "-o", str(out)])
        _check_cli(result)
        assert out.exists() == (result.exit_code == 0)
        assert path.read_bytes() == data


def test_cli_score_fuzzed_files(runner: CliRunner, tmp_path: Path) -> None:
    for path in _fuzzed_files(tmp_path, 8)[::2]:
        json_path = path.with_suffix(".json")
        json_path.write_bytes(path.read_bytes())
        result = runner.invoke(app, ["score", str(json_path), "--model", "default"])
        _check_cli(result)
