"""Size limits on everything Vinci reads or draws, in one place, and the guards that apply them.

Each limit has a default (the fields of :class:`Limits`) and an environment variable that
raises it (:data:`ENV`); :func:`current` reads them when called, so a limit can be raised for
one command (``VINCI_MAX_ROWS=100000 vinci score big.json -m default``). Every guard checks
*before* the memory is taken: a file's size before it is read, a picture's pixels before the
canvas is allocated. An exceeded limit is one line naming the file or option, the value, the
limit and the variable that raises it (docs/formats.md lists them).
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from vinci_cli.errors import InputError


@dataclass(frozen=True)
class Limits:
    """The largest inputs Vinci accepts (raise one with its :data:`ENV` variable)."""

    file_bytes: int = 64 * 2**20
    """Bytes of a text file read whole (sketch JSON, SVG, ``.gen.json``, TOML) and of one
    ``.ndjson`` line. Parsed JSON takes up to ~16x its size in Python objects; the largest
    real inputs here are the 3 MB ``.gen.json`` models."""
    npz_bytes: int = 512 * 2**20
    """Bytes of an ``.npz`` archive and of each of its members once decompressed (a zip
    bomb is refused before it is inflated). A Quick, Draw! class in sketch-rnn form unpacks
    to ~60 MB; the arrays are compact (int16 plus ~150 bytes a sketch)."""
    sketch_rows: int = 20_000
    """Stroke-3 rows of one sketch. Sketch-rnn data has at most a few hundred; a raw Quick,
    Draw! drawing a few thousand. A 1,000,000-row sketch would take minutes to score."""
    file_sketches: int = 500_000
    """Sketches in one file (a Quick, Draw! class file holds up to ~350,000)."""
    json_depth: int = 64
    """Nesting of ``[`` / ``{`` in a JSON document (sketch JSON needs 3, ``.gen.json`` 3).
    Python's parser itself fails near 1,000 levels with a RecursionError."""
    picture_pixels: int = 4096 * 4096
    """Pixels of one picture: a PNG, a GIF frame or an SVG's nominal size, grids included.
    A PNG is drawn at 4x4 supersampling, so this many pixels take ~16x3 bytes each (0.8 GB)."""
    gif_pixels: int = 2**28
    """Pixels of all the frames of an animated GIF together (frames are held until written)."""
    seed_size: float = 10_000.0
    """Pixels across a seed shape (``--size``); data offsets beyond 1e5 px are refused."""
    episodes: int = 1_000_000
    """Training episodes of one run (the paper's runs have 20 and 100; at ~4 s an episode a
    million is six weeks of this machine)."""
    responses: int = 1_000
    """Responses per item and subject of a Torrance run (the battery asks for 4–8)."""


ENV = {
    "file_bytes": "VINCI_MAX_FILE_BYTES",
    "npz_bytes": "VINCI_MAX_NPZ_BYTES",
    "sketch_rows": "VINCI_MAX_ROWS",
    "file_sketches": "VINCI_MAX_SKETCHES",
    "json_depth": "VINCI_MAX_JSON_DEPTH",
    "picture_pixels": "VINCI_MAX_PIXELS",
    "gif_pixels": "VINCI_MAX_GIF_PIXELS",
    "seed_size": "VINCI_MAX_SEED_SIZE",
    "episodes": "VINCI_MAX_EPISODES",
    "responses": "VINCI_MAX_RESPONSES",
}
"""The environment variable that sets each limit of :class:`Limits`."""

_UNITS = {"file_bytes": "bytes", "npz_bytes": "bytes", "sketch_rows": "rows",
          "file_sketches": "sketches", "json_depth": "levels", "picture_pixels": "pixels",
          "gif_pixels": "pixels", "seed_size": "pixels", "episodes": "episodes",
          "responses": "responses"}


def current() -> Limits:
    """The limits in force: the defaults, each overridden by its environment variable."""
    given: dict[str, Any] = {}
    for f in fields(Limits):
        raw = os.environ.get(ENV[f.name], "").strip()
        if not raw:
            continue
        kind = float if f.name == "seed_size" else int
        try:
            value = kind(raw.replace("_", ""))
        except ValueError:
            value = 0
        if not value > 0 or value != value or value == float("inf"):
            raise InputError(f"{ENV[f.name]}={raw!r}: must be a positive "
                             f"{'number' if kind is float else 'integer'}")
        given[f.name] = value
    return Limits(**given)


def over(name: str, value: float, where: str, error: type[InputError] = InputError,
         what: str | None = None) -> InputError | None:
    """The error to raise when ``value`` exceeds limit ``name`` (None when within it)."""
    limit = getattr(current(), name)
    if value <= limit:
        return None
    what = what or _UNITS[name]
    return error(f"{where}: {_number(value)} {what} is over the limit of {_number(limit)} "
                 f"(raise it with {ENV[name]}=N)")


def problem(name: str, value: float, what: str | None = None) -> str | None:
    """The text of the error (without a location) when ``value`` exceeds limit ``name``."""
    limit = getattr(current(), name)
    if value <= limit:
        return None
    return (f"{_number(value)} {what or _UNITS[name]} is over the limit of {_number(limit)} "
            f"(raise it with {ENV[name]}=N)")


def _number(value: float) -> str:
    """``16,777,216`` for whole numbers a person can read, ``1e+300`` for the rest."""
    if float(value).is_integer() and abs(value) < 1e15:
        return f"{int(value):,}"
    return f"{value:g}"


def check(name: str, value: float, where: str, error: type[InputError] = InputError,
          what: str | None = None) -> None:
    """Raise ``error`` (one line naming ``where``) when ``value`` exceeds limit ``name``."""
    exc = over(name, value, where, error, what)
    if exc is not None:
        raise exc


def read_bytes(path: Path, where: str, error: type[InputError] = InputError) -> bytes:
    """The bytes of ``path``, refused before reading when over ``file_bytes``.

    Reads at most one byte beyond the limit, so a file that grows (or a device that
    never ends) is refused as well. OSError is left to the caller.
    """
    limit = current().file_bytes
    size = path.stat().st_size
    check("file_bytes", size, where, error)
    chunks: list[bytes] = []
    got = 0
    with path.open("rb") as fh:
        # read(n) reserves n bytes up front: ask for what stat saw, then small chunks.
        while chunk := fh.read(min(limit + 1 - got, max(size + 1 - got, 2**16))):
            chunks.append(chunk)
            got += len(chunk)
            if got > limit:
                break
    check("file_bytes", got, where, error)
    return b"".join(chunks)


_JSON_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)
_BRACKETS = np.frombuffer(b"[]{}", dtype=np.uint8)


def json_depth(data: bytes) -> int:
    """How deeply ``[``/``{`` nest in JSON text (brackets inside strings do not count)."""
    # Strings out first, then a running sum over the brackets alone: C-speed, no recursion.
    bare = np.frombuffer(_JSON_STRING.sub(b'""', data), dtype=np.uint8)
    brackets = bare[np.isin(bare, _BRACKETS)]
    if not len(brackets):
        return 0
    steps = np.where((brackets == ord("[")) | (brackets == ord("{")), 1, -1)
    return int(np.cumsum(steps).max(initial=0))


def load_json(data: bytes | str, where: str, error: type[InputError] = InputError,
              **kwargs: Any) -> Any:
    """``json.loads`` that refuses nesting over ``json_depth`` before parsing.

    JSON errors (``json.JSONDecodeError``, ``UnicodeDecodeError``, ``ValueError``) are left to
    the caller, which knows what the file should have been.
    """
    raw = data.encode("utf-8", "surrogatepass") if isinstance(data, str) else data
    check("json_depth", json_depth(raw), where, error, "levels of nesting")
    try:
        return json.loads(data, **kwargs)
    except RecursionError:  # belt and braces: the depth check should have caught it
        raise error(f"{where}: JSON nested too deeply to read") from None


__all__ = ["ENV", "Limits", "check", "current", "json_depth", "load_json", "over", "read_bytes"]
