"""Sketch data on disk: sketch-rnn ``.npz``, Quick, Draw! ``.ndjson``, sketch JSON, SVG seeds.

Every reader returns stroke-3 in pixels (float32, see :mod:`vinci_cli.sketch.strokes`) and checks
what it reads: a missing file, a truncated or corrupt archive, a line that is not JSON, a
drawing of the wrong shape, NaN/inf or absurd offsets all raise a one-line
:class:`~vinci_cli.errors.DataFormatError` naming the file (and the line for ``.ndjson``).
Reading never writes anything; the one writer, :func:`write_sketches_json`, is atomic.
The formats are described in ``docs/formats.md``.
"""

from __future__ import annotations

import io
import itertools
import json
import pickle
import re
import struct
import zipfile
import zlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any
from xml.etree import ElementTree

import numpy as np

try:  # numpy >= 2
    from numpy._core import multiarray as np_multiarray
except ImportError:  # numpy 1.x
    from numpy.core import multiarray as np_multiarray  # type: ignore[no-redef]

from vinci_cli import fileio, limits
from vinci_cli.errors import DataFormatError
from vinci_cli.sketch.strokes import FloatArray, as_stroke3, check_finite, polylines_to_stroke3

NPZ_KEYS = ("train", "valid", "test")
"""The splits of a sketch-rnn ``.npz`` data set."""

NDJSON_META = ("word", "recognized", "key_id", "countrycode", "timestamp")
"""The Quick, Draw! fields kept as a record's metadata."""

MAX_OFFSET = 1e5
"""Offsets beyond this many pixels are taken as corrupt data, not a drawing."""

SEED_SUFFIXES = (".json", ".ndjson", ".svg", ".npz")
"""The seed-file formats :func:`read_seed_file` reads, by suffix."""


@dataclass(frozen=True, eq=False)
class SketchRecord:
    """One sketch: stroke-3 in pixels, how many leading rows are the seed, and metadata."""

    strokes: FloatArray
    """Stroke-3 ``(N, 3)`` float32 in pixels (a private copy, read-only)."""
    n_seed: int = 0
    """The first ``n_seed`` rows are the seed the drawing started from (0: none)."""
    meta: Mapping[str, Any] = field(default_factory=dict)
    """Everything else (``word``, ``model``, ``seed_shape``, ``temperature`` …), read-only."""

    def __post_init__(self) -> None:
        s = as_stroke3(self.strokes)
        s.setflags(write=False)
        object.__setattr__(self, "strokes", s)
        if not 0 <= int(self.n_seed) <= len(s):
            raise ValueError(f"n_seed must be in [0, {len(s)}], got {self.n_seed}")
        object.__setattr__(self, "n_seed", int(self.n_seed))
        object.__setattr__(self, "meta", MappingProxyType(dict(self.meta)))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SketchRecord):
            return NotImplemented
        return (self.n_seed == other.n_seed and np.array_equal(self.strokes, other.strokes)
                and dict(self.meta) == dict(other.meta))

    __hash__ = None  # type: ignore[assignment]  # equal by value, and mutable-looking

    def to_json(self) -> dict[str, Any]:
        """The sketch-JSON object of this record (``strokes``, ``n_seed``, then the metadata)."""
        meta = {k: _jsonable(v) for k, v in self.meta.items() if k not in ("strokes", "n_seed")}
        return {"strokes": _strokes_json(self.strokes), "n_seed": self.n_seed, **meta}


def _bad(path: Path | str, what: str, line: int | None = None) -> DataFormatError:
    where = f"{path}" if line is None else f"{path}, line {line}"
    return DataFormatError(f"{where}: {' '.join(str(what).split())}")


def _require_file(path: str | Path) -> Path:
    p = Path(path)
    if not p.exists():
        raise DataFormatError(f"{p}: no such file")
    if not p.is_file():
        raise DataFormatError(f"{p}: not a regular file")
    return p


def _read_capped(p: Path) -> bytes:
    """The bytes of ``p``, refused before reading when over the ``file_bytes`` limit."""
    try:
        return limits.read_bytes(p, str(p), DataFormatError)
    except OSError as exc:
        raise _bad(p, f"cannot be read ({exc.strerror or exc})") from exc


def _check_rows(n: int, path: Path, what: str, line: int | None = None) -> None:
    """Refuse a sketch of more than ``sketch_rows`` rows (before it is converted)."""
    exc = limits.over("sketch_rows", n, str(path), DataFormatError, f"rows in {what}")
    if exc is not None:
        raise _bad(path, str(exc).removeprefix(f"{path}: "), line)


def _checked(strokes: Any, path: Path, what: str, line: int | None = None) -> FloatArray:
    """Validate one stroke-3 sketch read from ``path`` (rows, shape, finiteness, offsets)."""
    _check_rows(len(strokes), path, what, line)
    try:
        arr = np.asarray(strokes)
        if arr.dtype == object:
            raise ValueError("ragged or non-numeric rows")
        if arr.size and (arr.ndim != 2 or arr.shape[1] != 3):
            raise ValueError(f"stroke-3 needs shape (N, 3), got {arr.shape}")
        # Check in float64 first: a float32 cast would turn absurd values into inf.
        arr = as_stroke3(check_finite(arr.astype(np.float64), MAX_OFFSET))
    except (ValueError, TypeError) as exc:
        raise _bad(path, f"{what}: {exc}", line) from exc
    if len(arr) and not np.all((arr[:, 2] == 0) | (arr[:, 2] == 1)):
        raise _bad(path, f"{what}: the lift column must hold 0 or 1", line)
    return arr


# --------------------------------------------------------------------------------------- npz


class _ArraysOnly(pickle.Unpickler):
    """Unpickles numpy arrays and nothing else: the globals a numpy object array of arrays
    needs (``np.save`` pickles one as ``_reconstruct`` + ``ndarray`` + ``dtype``). Any other
    global — ``os.system``, ``builtins.eval``, a class — is refused, so no code runs."""

    _ALLOWED: Mapping[tuple[str, str], Any] = MappingProxyType({
        ("numpy", "ndarray"): np.ndarray,
        ("numpy", "dtype"): np.dtype,
        # Files written by numpy 1.x name numpy.core, numpy 2.x numpy._core.
        ("numpy.core.multiarray", "_reconstruct"): np_multiarray._reconstruct,
        ("numpy._core.multiarray", "_reconstruct"): np_multiarray._reconstruct,
    })

    def find_class(self, module: str, name: str) -> Any:
        try:
            return self._ALLOWED[(module, name)]
        except KeyError:
            raise pickle.UnpicklingError(f"refused to load {module}.{name}: a sketch-rnn "
                                         "file holds numpy arrays only") from None

    def persistent_load(self, pid: Any) -> Any:
        raise pickle.UnpicklingError("refused a persistent reference")


def _npy_member(data: bytes, p: Path, key: str) -> list[np.ndarray]:
    """The sketches of one ``.npy`` member: an object array of numeric arrays."""
    fh = io.BytesIO(data)
    version = np.lib.format.read_magic(fh)
    if version == (1, 0):
        shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
    elif version == (2, 0):
        shape, _, dtype = np.lib.format.read_array_header_2_0(fh)
    else:
        raise _bad(p, f"split {key!r}: .npy format {version} is not supported")
    if len(shape) != 1:
        raise _bad(p, f"split {key!r} must be a 1-D array of sketches, got shape {shape}")
    if dtype != np.dtype(object):
        raise _bad(p, f"split {key!r} must be an object array of (N, 3) sketches, got dtype "
                   f"{dtype}")
    limits.check("file_sketches", shape[0], f"{p}: split {key!r}", DataFormatError)
    items = _ArraysOnly(fh, encoding="latin1").load()
    if type(items) is not np.ndarray or items.dtype != object or items.shape != tuple(shape):
        raise _bad(p, f"split {key!r}: the pickled data is not the {shape} array its header "
                   "announces")
    sketches = list(items)
    total = 0
    for i, s in enumerate(sketches):
        if type(s) is not np.ndarray or s.dtype.kind not in "iuf":
            raise _bad(p, f"split {key!r} sketch {i}: not a numeric array "
                       f"({type(s).__name__})")
        total += s.nbytes
    # The pickle could point at one array a million times (memo references): count the data
    # it expands to against what the member holds.
    if total > len(data):
        raise _bad(p, f"split {key!r}: its sketches hold {total:,} bytes, more than the "
                   f"{len(data):,} bytes stored (shared references)")
    return sketches


def load_npz(path: str | Path) -> dict[str, list[FloatArray]]:
    """Read a sketch-rnn ``.npz`` data set: ``{"train": [...], "valid": [...], "test": [...]}``.

    Each split is a list of float32 stroke-3 arrays in pixels (the files hold int16). The
    object arrays are unpickled by :class:`_ArraysOnly`: numpy arrays only, no code runs.
    Archive and member sizes are checked (``limits``) before anything is decompressed.
    """
    p = _require_file(path)
    limits.check("npz_bytes", p.stat().st_size, str(p), DataFormatError)
    out: dict[str, list[FloatArray]] = {}
    try:
        with zipfile.ZipFile(p) as zf:
            members = {n[:-4] if n.endswith(".npy") else n: zf.getinfo(n)
                       for n in zf.namelist()}
            missing = [k for k in NPZ_KEYS if k not in members]
            if missing:
                raise _bad(p, f"not a sketch-rnn data set: missing split(s) {', '.join(missing)}"
                           f" (has {', '.join(members) or 'nothing'})")
            for key in NPZ_KEYS:
                info = members[key]
                limits.check("npz_bytes", info.file_size, f"{p}: split {key!r} unpacked",
                             DataFormatError)
                with zf.open(info) as fh:
                    data = fh.read(info.file_size + 1)
                split = _npy_member(data, p, key)
                out[key] = [_checked(s, p, f"split {key!r} sketch {i}")
                            for i, s in enumerate(split)]
    except DataFormatError:
        raise
    except (zipfile.BadZipFile, zlib.error, EOFError, pickle.UnpicklingError, OSError, ValueError,
            KeyError, AttributeError, ImportError, IndexError, TypeError, MemoryError,
            RecursionError, NotImplementedError, OverflowError, struct.error,
            UnicodeDecodeError) as exc:
        raise _bad(p, f"not a readable .npz archive (truncated or corrupt: "
                   f"{type(exc).__name__}: {exc})") from exc
    return out


# ------------------------------------------------------------------------------------ ndjson


def _ndjson_record(obj: Any, path: Path, line: int) -> SketchRecord:
    if not isinstance(obj, dict):
        raise _bad(path, "a record must be a JSON object", line)
    drawing = obj.get("drawing")
    if not isinstance(drawing, list) or not drawing:
        raise _bad(path, "no 'drawing' list of strokes", line)
    lines = []
    points = 0
    for j, stroke in enumerate(drawing):
        # Simplified files hold [xs, ys]; raw ones [xs, ys, ts] (times are ignored).
        if not isinstance(stroke, list) or len(stroke) not in (2, 3):
            raise _bad(path, f"stroke {j} must be [xs, ys] (or [xs, ys, ts])", line)
        xs, ys = stroke[0], stroke[1]
        if not (isinstance(xs, list) and isinstance(ys, list)) or len(xs) != len(ys) or not xs:
            raise _bad(path, f"stroke {j}: xs and ys must be non-empty lists of equal length",
                       line)
        points += len(xs)
        _check_rows(points, path, "drawing", line)
        xy = np.array([xs, ys])
        if xy.ndim != 2 or xy.dtype.kind not in "iuf":
            raise _bad(path, f"stroke {j}: coordinates must be numbers", line)
        lines.append(xy.T.astype(np.float64))
    strokes = _checked(polylines_to_stroke3(lines), path, "drawing", line)
    meta = {k: obj[k] for k in NDJSON_META if k in obj}
    return SketchRecord(strokes, 0, meta)


def read_ndjson(path: str | Path, limit: int | None = None) -> list[SketchRecord]:
    """Read a Quick, Draw! (simplified) ``.ndjson`` file, one sketch per line.

    Blank lines are skipped; ``limit`` stops after that many sketches. The absolute
    ``drawing`` becomes stroke-3 (its first row moves from the origin to the first point).
    """
    p = _require_file(path)
    lim = limits.current()
    records: list[SketchRecord] = []
    with p.open("rb") as fh:
        # readline(n) stops at n bytes: one endless line cannot fill the memory.
        for number, raw in enumerate(iter(lambda: fh.readline(lim.file_bytes + 1), b""), 1):
            if limit is not None and len(records) >= limit:
                break
            if len(raw) > lim.file_bytes:
                raise _bad(p, f"line longer than the limit of {lim.file_bytes:,} bytes (raise "
                           f"it with {limits.ENV['file_bytes']}=N)", number)
            if not raw.strip():
                continue
            if len(records) >= lim.file_sketches:
                raise _bad(p, f"more than the limit of {lim.file_sketches:,} sketches (raise "
                           f"it with {limits.ENV['file_sketches']}=N)", number)
            try:
                obj = limits.load_json(raw.decode("utf-8"), f"{p}, line {number}",
                                       DataFormatError)
            except UnicodeDecodeError as exc:
                raise _bad(p, f"not UTF-8 text ({exc.reason})", number) from exc
            except json.JSONDecodeError as exc:
                raise _bad(p, f"not JSON ({exc.msg} at column {exc.colno})", number) from exc
            records.append(_ndjson_record(obj, p, number))
    if not records and limit != 0:
        raise _bad(p, "holds no drawings")
    return records


# ------------------------------------------------------------------------------- sketch JSON


def _jsonable(value: Any) -> Any:
    """Numpy scalars and arrays → plain JSON values."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


def _num(v: np.float32) -> int | float:
    # The shortest decimal that reads back as the same float32 (lossless and compact).
    f = float(str(v))
    return int(f) if f.is_integer() and abs(f) < 2**53 else f


def _strokes_json(strokes: FloatArray) -> list[list[int | float]]:
    return [[_num(dx), _num(dy), int(lift > 0.5)] for dx, dy, lift in strokes]


def _sketch_object(obj: Any, path: Path, what: str) -> SketchRecord:
    if not isinstance(obj, dict):
        raise _bad(path, f"{what} must be a JSON object with a 'strokes' list")
    if "strokes" not in obj:
        raise _bad(path, f"{what} has no 'strokes' list")
    rows = obj["strokes"]
    if isinstance(rows, list):
        _check_rows(len(rows), path, what)
    if not isinstance(rows, list) or not all(
        isinstance(r, list) and len(r) == 3
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in r)
        for r in rows
    ):
        raise _bad(path, f"{what}: 'strokes' must be a list of [dx, dy, lift] numbers")
    strokes = _checked(np.array(rows, dtype=np.float64).reshape(-1, 3), path, what)
    n_seed = obj.get("n_seed", 0)
    if isinstance(n_seed, bool) or not isinstance(n_seed, int) or not 0 <= n_seed <= len(strokes):
        raise _bad(path, f"{what}: 'n_seed' must be an integer in [0, {len(strokes)}], got "
                   f"{n_seed!r}")
    meta = {k: v for k, v in obj.items() if k not in ("strokes", "n_seed")}
    return SketchRecord(strokes, n_seed, meta)


def _parse_json_constant(name: str) -> Any:
    raise ValueError(f"{name} is not allowed")


def read_sketches(path: str | Path) -> list[SketchRecord]:
    """Read the project's sketch JSON: one object, or a list of them, each with ``strokes``."""
    p = _require_file(path)
    data = _read_capped(p)
    try:
        obj = limits.load_json(data.decode("utf-8"), str(p), DataFormatError,
                               parse_constant=_parse_json_constant)
    except DataFormatError:
        raise
    except (json.JSONDecodeError, UnicodeDecodeError, ValueError) as exc:
        raise _bad(p, f"not a sketch JSON file ({exc})") from exc
    if isinstance(obj, list):
        if not obj:
            raise _bad(p, "holds an empty list of sketches")
        limits.check("file_sketches", len(obj), str(p), DataFormatError)
        return [_sketch_object(o, p, f"sketch {i}") for i, o in enumerate(obj)]
    return [_sketch_object(obj, p, "the sketch")]


def write_sketches_json(path: str | Path, records: Iterable[SketchRecord]) -> Path:
    """Write records as sketch JSON (an object for one, a list for several), atomically."""
    objs = [r.to_json() for r in records]
    return fileio.write_json(path, objs[0] if len(objs) == 1 else objs, indent=None)


# -------------------------------------------------------------------------------- SVG seeds

_SVG_NS = re.compile(r"^\{[^}]*\}")
_TOKEN = re.compile(r"([MmLlHhVvCcSsQqTtAaZz])|([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)")
_ARITY = {"M": 2, "L": 2, "H": 1, "V": 1, "C": 6, "S": 4, "Q": 4, "T": 2, "Z": 0}
CURVE_SEGMENTS = 12
"""Line segments per Bézier curve when an SVG path is flattened."""


def _bezier(points: Sequence[np.ndarray]) -> np.ndarray:
    """Points of a quadratic or cubic Bézier (de Casteljau form), without its start point."""
    t = np.linspace(0.0, 1.0, CURVE_SEGMENTS + 1)[1:, None]
    if len(points) == 3:
        p0, p1, p2 = points
        return (1 - t) ** 2 * p0 + 2 * (1 - t) * t * p1 + t**2 * p2
    p0, p1, p2, p3 = points
    return (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * p1 + 3 * (1 - t) * t**2 * p2 + t**3 * p3


class TooManyPoints(ValueError):
    """An SVG path holds more tokens than ``max_tokens``."""


def parse_svg_path(d: str, max_tokens: int | None = None) -> list[np.ndarray]:
    """Flatten an SVG path's ``d`` into absolute polylines (one per subpath).

    Knows M, L, H, V, C, S, Q, T and Z, absolute and relative; raises ValueError otherwise
    (elliptical arcs ``A`` are not flattened), :class:`TooManyPoints` beyond ``max_tokens``
    commands and numbers (checked before they are collected).
    """
    found = _TOKEN.finditer(d)
    if max_tokens is not None:
        found = itertools.islice(found, max_tokens + 1)
    tokens = [m.groups() for m in found]
    if max_tokens is not None and len(tokens) > max_tokens:
        raise TooManyPoints(f"more than {max_tokens:,} commands and numbers")
    leftover = _TOKEN.sub("", d).replace(",", "").strip()
    if leftover:
        raise ValueError(f"unexpected text {leftover[:20]!r} in path data")
    lines: list[list[np.ndarray]] = []
    cur = np.zeros(2)
    start = np.zeros(2)
    last_ctrl: np.ndarray | None = None
    cmd = ""
    i = 0

    def take(k: int) -> list[float]:
        nonlocal i
        vals = []
        while len(vals) < k:
            if i >= len(tokens) or tokens[i][0]:
                raise ValueError(f"command {cmd!r} needs {k} numbers")
            vals.append(float(tokens[i][1]))
            i += 1
        return vals

    while i < len(tokens):
        letter = tokens[i][0]
        if letter:
            cmd = letter
            i += 1
        elif not cmd:
            raise ValueError("path data must start with a command")
        elif cmd in "Mm":
            cmd = "l" if cmd == "m" else "L"  # extra pairs after M are line-tos
        up = cmd.upper()
        if up == "A":
            raise ValueError("elliptical arc commands (A/a) are not supported")
        rel = cmd.islower()
        base = cur if rel else np.zeros(2)
        if up == "Z":
            if lines and len(lines[-1]):
                lines[-1].append(start.copy())
            cur = start.copy()
            last_ctrl = None
            # Z takes no numbers; a following number without a letter is an error.
            if i < len(tokens) and not tokens[i][0]:
                raise ValueError("numbers after Z")
            continue
        nums = take(_ARITY[up])
        if up == "M":
            cur = base + nums
            start = cur.copy()
            lines.append([cur.copy()])
            last_ctrl = None
            continue
        if not lines:
            lines.append([cur.copy()])
        run = lines[-1]
        if up == "L":
            cur = base + nums
            run.append(cur.copy())
            last_ctrl = None
        elif up == "H":
            cur = np.array([(cur[0] if rel else 0.0) + nums[0], cur[1]])
            run.append(cur.copy())
            last_ctrl = None
        elif up == "V":
            cur = np.array([cur[0], (cur[1] if rel else 0.0) + nums[0]])
            run.append(cur.copy())
            last_ctrl = None
        elif up == "C":
            c1, c2, end = base + nums[0:2], base + nums[2:4], base + nums[4:6]
            run.extend(_bezier([cur, c1, c2, end]))
            cur, last_ctrl = end, c2
        elif up == "S":
            c1 = 2 * cur - last_ctrl if last_ctrl is not None else cur.copy()
            c2, end = base + nums[0:2], base + nums[2:4]
            run.extend(_bezier([cur, c1, c2, end]))
            cur, last_ctrl = end, c2
        elif up == "Q":
            c, end = base + nums[0:2], base + nums[2:4]
            run.extend(_bezier([cur, c, end]))
            cur, last_ctrl = end, c
        elif up == "T":
            c = 2 * cur - last_ctrl if last_ctrl is not None else cur.copy()
            end = base + nums
            run.extend(_bezier([cur, c, end]))
            cur, last_ctrl = end, c
    return [np.array(r, dtype=np.float64) for r in lines if len(r) > 1]


def _points_attr(text: str) -> np.ndarray:
    vals = [float(v) for v in re.split(r"[\s,]+", text.strip()) if v]
    if len(vals) % 2:
        raise ValueError("odd number of coordinates in 'points'")
    return np.array(vals, dtype=np.float64).reshape(-1, 2)


def read_svg(path: str | Path) -> SketchRecord:
    """Read the lines of an SVG as a seed sketch (stroke-3 in the SVG's user units).

    Uses ``<path>`` (curves flattened), ``<polyline>``, ``<polygon>`` and ``<line>``
    elements in document order; ``transform`` attributes are refused rather than ignored.
    """
    p = _require_file(path)
    data = _read_capped(p)
    # A seed needs no DTD: refusing one rules out entity expansion ("billion laughs").
    if b"<!DOCTYPE" in data or b"<!ENTITY" in data:
        raise _bad(p, "has a DOCTYPE or ENTITY declaration (not allowed in SVG seeds)")
    rows = limits.current().sketch_rows
    # Each element costs a few hundred bytes as a tree node; a seed has at most `rows` points.
    tags = data.count(b"<")
    if tags > rows:
        raise _bad(p, f"holds {tags:,} tags, over the limit of {rows:,} rows of a sketch "
                   f"(raise it with {limits.ENV['sketch_rows']}=N)")
    try:
        root = ElementTree.fromstring(data)
    except (ElementTree.ParseError, UnicodeDecodeError, RecursionError) as exc:
        raise _bad(p, f"not an XML/SVG file ({exc})") from exc
    if _SVG_NS.sub("", root.tag) != "svg":
        raise _bad(p, f"the root element is <{_SVG_NS.sub('', root.tag)}>, not <svg>")
    lines: list[np.ndarray] = []
    for el in root.iter():
        tag = _SVG_NS.sub("", el.tag)
        if el.get("transform"):
            raise _bad(p, f"<{tag}> has a transform attribute (not supported in seeds)")
        if tag not in ("path", "polyline", "polygon", "line"):
            continue
        try:
            if tag == "path":
                # A point takes at most 3 tokens ("M x y"); a curve makes 12 from 6 numbers.
                lines.extend(parse_svg_path(el.get("d", ""), 3 * rows + 8))
                _check_rows(sum(len(ln) for ln in lines), p, "drawing")
            elif tag in ("polyline", "polygon"):
                pts = _points_attr(el.get("points", ""))
                if tag == "polygon" and len(pts) > 1:
                    pts = np.vstack([pts, pts[:1]])
                if len(pts) > 1:
                    lines.append(pts)
            else:
                lines.append(np.array([[float(el.get(a, 0)) for a in ("x1", "y1")],
                                       [float(el.get(a, 0)) for a in ("x2", "y2")]]))
        except TooManyPoints as exc:
            raise _bad(p, f"<{tag}>: {exc}, over the limit of {rows:,} rows of a sketch "
                       f"(raise it with {limits.ENV['sketch_rows']}=N)") from exc
        except ValueError as exc:
            raise _bad(p, f"<{tag}>: {exc}") from exc
    _check_rows(sum(len(ln) for ln in lines), p, "drawing")
    if not lines:
        raise _bad(p, "holds no usable <path>, <polyline>, <polygon> or <line>")
    strokes = _checked(polylines_to_stroke3(lines), p, "drawing")
    return SketchRecord(strokes, 0, {"source": p.name})


# -------------------------------------------------------------------------------- seed files


def read_seed_file(path: str | Path) -> SketchRecord:
    """Read a seed drawing: sketch JSON (first record), ``.ndjson`` (first line), SVG, or a
    sketch-rnn ``.npz`` (the first sketch of its ``test`` split).

    The format comes from the suffix alone, never from the content: a file is only read by
    the reader its name asks for. The record's ``n_seed`` is set to all its rows (the whole
    drawing is the seed).
    """
    p = _require_file(path)
    suffix = p.suffix.lower()
    if suffix not in SEED_SUFFIXES:
        raise _bad(p, f"unknown seed format {suffix or '(no suffix)'!r}; use a "
                   f"{', '.join(SEED_SUFFIXES)} file")
    if suffix == ".svg":
        rec = read_svg(p)
    elif suffix == ".ndjson":
        rec = read_ndjson(p, limit=1)[0]
    elif suffix == ".npz":
        test = load_npz(p)["test"]
        if not test:
            raise _bad(p, "the 'test' split is empty")
        rec = SketchRecord(test[0], 0, {"source": p.name, "split": "test", "index": 0})
    else:
        rec = read_sketches(p)[0]
    if len(rec.strokes) == 0:
        raise _bad(p, "the seed drawing is empty")
    meta = dict(rec.meta)
    return SketchRecord(rec.strokes, len(rec.strokes), meta)

