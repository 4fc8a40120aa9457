"""Atomic file writes: a temp file in the target's folder, fsync, then rename.

A crash or an exception mid-write never leaves a half-written file behind. A killed
process (SIGKILL, power loss) can leave its temp file, ``.NAME.XXXXXXXX.tmp``:
:func:`remove_leftovers` removes those, and :mod:`vinci_cli.folders` calls it under the
folder's lock before a command writes there again.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

TEMP_SUFFIX = ".tmp"
_LEFTOVER = re.compile(r"^\..+\.[a-z0-9_]{8}\.tmp$")
"""The names :func:`atomic_open`'s temp files have (``tempfile.mkstemp``'s 8 characters)."""


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "w") -> Iterator[IO[Any]]:
    """Open a temp file beside ``path``; on clean exit it replaces ``path`` atomically."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open supports 'w' and 'wb', not {mode!r}")
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=TEMP_SUFFIX, dir=target.parent)
    try:
        with os.fdopen(fd, mode, **({} if "b" in mode else {"encoding": "utf-8"})) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        # mkstemp creates 0600; give the file the mode a plain open() would have.
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically and return the path."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically and return the path."""
    with atomic_open(path, "w") as fh:
        fh.write(text)
    return Path(path)


def write_json(path: str | os.PathLike[str], obj: Any, indent: int | None = 2) -> Path:
    """Serialise ``obj`` as JSON to ``path`` atomically (NaN is refused, not written)."""
    return write_text(path, json.dumps(obj, indent=indent, allow_nan=False) + "\n")


def is_leftover(name: str) -> bool:
    """Whether a file name is one of :func:`atomic_open`'s temp files."""
    return bool(_LEFTOVER.match(name))


def remove_leftovers(folder: str | os.PathLike[str]) -> list[Path]:
    """Delete the temp files a killed writer left in ``folder`` and its subfolders; only
    the folder's one writer (who holds its lock) may call this. Returns what was removed."""
    removed = []
    for root, _dirs, files in os.walk(folder):
        for name in files:
            if is_leftover(name):
                path = Path(root) / name
                with contextlib.suppress(FileNotFoundError):
                    path.unlink()
                    removed.append(path)
    return removed
