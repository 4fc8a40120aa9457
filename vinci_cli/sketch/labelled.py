"""Labelled stroke sets: sketches with a class each, in train/valid/test splits.

The file is a plain ``.npz`` of numeric arrays only (no pickled objects, so it loads with
``allow_pickle=False``): per split ``{split}_rows (R, 3) float32`` (all sketches' stroke-3
rows, pixels, concatenated), ``{split}_ends (N,) int64`` (the row where each sketch ends) and
``{split}_labels (N,) int64`` (an index into ``classes``, a unicode array), plus
``format = "vinci-labelled"`` and ``format_version``. Vinci writes it for the teacher
samples of distillation (:mod:`vinci_cli.model.distill`); a class-conditional
``vinci pretrain`` and the recogniser's training read it.
"""

from __future__ import annotations

import io
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vinci_cli import fileio, limits
from vinci_cli.errors import DataFormatError

FORMAT_NAME = "vinci-labelled"
FORMAT_VERSION = 1
SPLITS = ("train", "valid", "test")

FloatArray = NDArray[np.float32]


@dataclass(frozen=True)
class LabelledSplit:
    """Sketches (stroke-3, pixels) and their class indices."""

    sketches: list[FloatArray]
    labels: NDArray[np.int64]

    def __post_init__(self) -> None:
        if len(self.sketches) != len(self.labels):
            raise ValueError(f"{len(self.sketches)} sketches but {len(self.labels)} labels")


@dataclass(frozen=True)
class LabelledSet:
    """Class names and the three labelled splits."""

    classes: tuple[str, ...]
    train: LabelledSplit
    valid: LabelledSplit
    test: LabelledSplit

    def split(self, name: str) -> LabelledSplit:
        return {"train": self.train, "valid": self.valid, "test": self.test}[name]


def is_labelled_file(path: str | Path) -> bool:
    """Whether ``path`` is a ``.npz`` holding a labelled set (checks member names only)."""
    p = Path(path)
    if p.suffix.lower() != ".npz" or not p.is_file():
        return False
    try:
        with zipfile.ZipFile(p) as zf:
            return "format.npy" in zf.namelist() and "classes.npy" in zf.namelist()
    except (zipfile.BadZipFile, OSError):
        return False


def save_labelled(path: str | Path, data: LabelledSet) -> Path:
    """Write ``data`` atomically as a compressed ``.npz`` of numeric arrays."""
    arrays: dict[str, np.ndarray] = {
        "format": np.array(FORMAT_NAME),
        "format_version": np.array(FORMAT_VERSION),
        "classes": np.array(data.classes, dtype=np.str_),
    }
    for name in SPLITS:
        part = data.split(name)
        lens = np.array([len(s) for s in part.sketches], dtype=np.int64)
        rows = (np.concatenate(part.sketches).astype(np.float32) if part.sketches
                else np.zeros((0, 3), np.float32))
        arrays[f"{name}_rows"] = rows
        arrays[f"{name}_ends"] = np.cumsum(lens)
        arrays[f"{name}_labels"] = np.asarray(part.labels, dtype=np.int64)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return fileio.write_bytes(Path(path), buf.getvalue())


def load_labelled(path: str | Path) -> LabelledSet:
    """Read a labelled set; a malformed file raises :class:`DataFormatError` naming it."""
    p = Path(path)
    limits.check("npz_bytes", p.stat().st_size, str(p), DataFormatError)
    try:
        with np.load(p, allow_pickle=False) as z:
            if str(z["format"]) != FORMAT_NAME:
                raise DataFormatError(f"{p}: not a {FORMAT_NAME} file")
            if int(z["format_version"]) != FORMAT_VERSION:
                raise DataFormatError(
                    f"{p}: format_version {int(z['format_version'])} is not supported "
                    f"(this Vinci reads {FORMAT_VERSION})")
            classes = tuple(str(c) for c in z["classes"])
            parts = {}
            for name in SPLITS:
                rows = np.asarray(z[f"{name}_rows"], dtype=np.float32)
                ends = np.asarray(z[f"{name}_ends"], dtype=np.int64)
                labels = np.asarray(z[f"{name}_labels"], dtype=np.int64)
                if rows.ndim != 2 or rows.shape[1] != 3 or not np.isfinite(rows).all():
                    raise DataFormatError(f"{p}: {name}_rows must be finite (R, 3) rows")
                if len(ends) != len(labels) or (len(ends) and (
                        np.any(np.diff(ends) < 1) or ends[0] < 1 or ends[-1] != len(rows))):
                    raise DataFormatError(f"{p}: {name}_ends do not cut {name}_rows")
                if len(labels) and (labels.min() < 0 or labels.max() >= len(classes)):
                    raise DataFormatError(f"{p}: {name}_labels outside the {len(classes)} classes")
                starts = np.concatenate([[0], ends[:-1]]) if len(ends) else ends
                parts[name] = LabelledSplit(
                    [rows[a:b] for a, b in zip(starts, ends, strict=True)], labels)
    except DataFormatError:
        raise
    except (KeyError, ValueError, OSError, zipfile.BadZipFile, EOFError) as exc:
        raise DataFormatError(f"{p}: not a readable labelled set ({exc})") from None
    return LabelledSet(classes, parts["train"], parts["valid"], parts["test"])


def merge_labelled(sets: Sequence[LabelledSet], names: Sequence[str]) -> LabelledSet:
    """One labelled set of several with the same classes (splits concatenated in order)."""
    first = sets[0]
    for other, name in zip(sets[1:], names[1:], strict=True):
        if other.classes != first.classes:
            raise DataFormatError(f"{name}: its classes differ from those of "
                                  f"{names[0]}")
    if len(sets) == 1:
        return first

    def cat(split: str) -> LabelledSplit:
        parts = [s.split(split) for s in sets]
        return LabelledSplit([x for p in parts for x in p.sketches],
                             np.concatenate([p.labels for p in parts]).astype(np.int64))

    return LabelledSet(first.classes, cat("train"), cat("valid"), cat("test"))
