"""Sketch data on disk: sketch-rnn ``.npz``, Quick, Draw! ``.ndjson``, sketch JSON, SVG seeds.

Every reader returns stroke-3 in pixels (float32, see :mod:`vinci_cli.sketch.strokes`) and checks
what it reads: a missing file, a truncated or corrupt archive, a line that is not JSON, a
drawing of the wrong shape, NaN/inf or absurd offsets all raise a one-line
:class:`~vinci_cli.errors.DataFormatError` naming the file (and the line for ``.ndjson``).
Reading never writes anything; the one writer, :func:`write_sketches_json`, is atomic.
The formats are described in ``docs/formats.md``.
"""

from __future__ import annotations

import json
import pickle
import re
import zipfile
import zlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any
from xml.etree import ElementTree

import numpy as np

from vinci_cli import fileio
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


def _checked(strokes: Any, path: Path, what: str, line: int | None = None) -> FloatArray:
    """Validate one stroke-3 sketch read from ``path`` (shape, finiteness, offset range)."""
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


def load_npz(path: str | Path) -> dict[str, list[FloatArray]]:
    """Read a sketch-rnn ``.npz`` data set: ``{"train": [...], "valid": [...], "test": [...]}``.

    Each split is a list of float32 stroke-3 arrays in pixels (the files hold int16).
    """
    p = _require_file(path)
    out: dict[str, list[FloatArray]] = {}
    try:
        with np.load(p, allow_pickle=True, encoding="latin1") as npz:
            missing = [k for k in NPZ_KEYS if k not in npz.files]
            if missing:
                raise _bad(p, f"not a sketch-rnn data set: missing split(s) {', '.join(missing)}"
                           f" (has {', '.join(npz.files) or 'nothing'})")
            for key in NPZ_KEYS:
                split = npz[key]
                if split.ndim != 1:
                    raise _bad(p, f"split {key!r} must be a 1-D array of sketches, got shape "
                               f"{split.shape}")
                out[key] = [_checked(s, p, f"split {key!r} sketch {i}")
                            for i, s in enumerate(split)]
    except DataFormatError:
        raise
    except (zipfile.BadZipFile, zlib.error, EOFError, pickle.UnpicklingError, OSError, ValueError,
            KeyError, AttributeError, ImportError, IndexError, TypeError) as exc:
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
    for j, stroke in enumerate(drawing):
        # Simplified files hold [xs, ys]; raw ones [xs, ys, ts] (times are ignored).
        if not isinstance(stroke, list) or len(stroke) not in (2, 3):
            raise _bad(path, f"stroke {j} must be [xs, ys] (or [xs, ys, ts])", line)
        xs, ys = stroke[0], stroke[1]
        if not (isinstance(xs, list) and isinstance(ys, list)) or len(xs) != len(ys) or not xs:
            raise _bad(path, f"stroke {j}: xs and ys must be non-empty lists of equal length",
                       line)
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
    records: list[SketchRecord] = []
    try:
        with p.open("r", encoding="utf-8") as fh:
            for number, text in enumerate(fh, start=1):
                if limit is not None and len(records) >= limit:
                    break
                if not text.strip():
                    continue
                try:
                    obj = json.loads(text)
                except json.JSONDecodeError as exc:
                    raise _bad(p, f"not JSON ({exc.msg} at column {exc.colno})", number) from exc
                records.append(_ndjson_record(obj, p, number))
    except UnicodeDecodeError as exc:
        raise _bad(p, f"not UTF-8 text ({exc.reason})") from exc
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
    try:
        obj = json.loads(p.read_text(encoding="utf-8"), parse_constant=_parse_json_constant)
    except (json.JSONDecodeError, UnicodeDecodeError, ValueError) as exc:
        raise _bad(p, f"not a sketch JSON file ({exc})") from exc
    if isinstance(obj, list):
        if not obj:
            raise _bad(p, "holds an empty list of sketches")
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


def parse_svg_path(d: str) -> list[np.ndarray]:
    """Flatten an SVG path's ``d`` into absolute polylines (one per subpath).

    Knows M, L, H, V, C, S, Q, T and Z, absolute and relative; raises ValueError otherwise
    (elliptical arcs ``A`` are not flattened).
    """
    tokens = _TOKEN.findall(d)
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
    try:
        root = ElementTree.parse(p).getroot()
    except (ElementTree.ParseError, UnicodeDecodeError) as exc:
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
                lines.extend(parse_svg_path(el.get("d", "")))
            elif tag in ("polyline", "polygon"):
                pts = _points_attr(el.get("points", ""))
                if tag == "polygon" and len(pts) > 1:
                    pts = np.vstack([pts, pts[:1]])
                if len(pts) > 1:
                    lines.append(pts)
            else:
                lines.append(np.array([[float(el.get(a, 0)) for a in ("x1", "y1")],
                                       [float(el.get(a, 0)) for a in ("x2", "y2")]]))
        except ValueError as exc:
            raise _bad(p, f"<{tag}>: {exc}") from exc
    if not lines:
        raise _bad(p, "holds no usable <path>, <polyline>, <polygon> or <line>")
    strokes = _checked(polylines_to_stroke3(lines), p, "drawing")
    return SketchRecord(strokes, 0, {"source": p.name})


# -------------------------------------------------------------------------------- seed files


def read_seed_file(path: str | Path) -> SketchRecord:
    """Read a seed drawing: sketch JSON (first record), ``.ndjson`` (first line), SVG, or a
    sketch-rnn ``.npz`` (the first sketch of its ``test`` split).

    The format comes from the suffix; any other suffix is sniffed from the content. The
    record's ``n_seed`` is set to all its rows (the whole drawing is the seed).
    """
    p = _require_file(path)
    suffix = p.suffix.lower()
    if suffix not in SEED_SUFFIXES:
        with p.open("rb") as fh:
            head = fh.read(512).lstrip()
        if head.startswith(b"PK"):
            suffix = ".npz"
        elif head.startswith(b"<"):
            suffix = ".svg"
        elif head.startswith(b"{") and b'"drawing"' in head:
            suffix = ".ndjson"
        elif head.startswith((b"{", b"[")):
            suffix = ".json"
        else:
            raise _bad(p, f"unknown seed format; use a {', '.join(SEED_SUFFIXES)} file")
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

