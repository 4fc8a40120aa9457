"""Every folder a Vinci command writes knows whose it is.

A training run, a pre-training run, a model-store entry and a Torrance report each carry a
marker file, ``.vinci-folder.json`` (``{"kind": ..., "format_version": 1}``), written
atomically when the folder is created. A command writes only into a missing or empty
folder, or into one of its own kind that it was asked to continue (``--resume``), and
refuses anything else in one line naming the folder and what it holds. Folders of the
Vinci versions before the marker are recognised by their files (:func:`legacy_kind`).

While a command writes a folder it holds an exclusive advisory lock (``fcntl.flock``,
non-blocking) on ``.vinci-lock`` inside it: a second writer is refused at once
(:class:`FolderInUseError`). Under the lock, the temp files a killed command left behind
(:func:`vinci_cli.fileio.remove_leftovers`) are removed before anything is written.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from pathlib import Path

from vinci_cli import fileio
from vinci_cli.errors import InputError, VinciError

try:  # advisory locks are POSIX; elsewhere a folder is not locked
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

MARKER = ".vinci-folder.json"
LOCK_FILE = ".vinci-lock"
FORMAT_VERSION = 1

TRAIN_RUN = "train-run"
PRETRAIN_RUN = "pretrain-run"
MODEL = "model"
REPORT = "torrance-report"
SWEEP = "sweep"
RECOGNISER_RUN = "recogniser-run"
RECOGNISER_ENSEMBLE = "recogniser-ensemble"
KINDS = {
    TRAIN_RUN: "a run of vinci train",
    PRETRAIN_RUN: "a run of vinci pretrain",
    MODEL: "a Sketch-RNN model",
    REPORT: "a report of vinci torrance",
    SWEEP: "a sweep of vinci sweep",
    RECOGNISER_RUN: "a run of vinci recogniser train",
    RECOGNISER_ENSEMBLE: "a recogniser made by vinci recogniser combine",
}
"""Each kind and how a refusal names it."""
_RESUME = {TRAIN_RUN: "vinci train --resume", PRETRAIN_RUN: "vinci pretrain --resume",
           SWEEP: "vinci sweep --resume", RECOGNISER_RUN: "vinci recogniser train --resume"}
# The formats the earlier versions wrote (the leaf cannot import the wings that own them).
_PRETRAIN_FORMAT = "vinci-pretrain-checkpoint"
_MODEL_FORMAT = "vinci-sketch-rnn"
_REPORT_FORMAT = "vinci-torrance"


class FolderInUseError(VinciError):
    """Another Vinci command holds the folder's lock."""


def _format_of(path: Path) -> str | None:
    """The ``format`` field of the JSON file at ``path`` (None when absent or unreadable)."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    return doc.get("format") if isinstance(doc, dict) else None


def legacy_kind(path: str | os.PathLike[str]) -> str | None:
    """The kind of a folder without a marker, from the files earlier versions wrote."""
    p = Path(path)
    if _format_of(p / "checkpoint.json") == _PRETRAIN_FORMAT or (p / "trainer.pt").is_file():
        return PRETRAIN_RUN
    if (p / "checkpoint.json").is_file() and (p / "metrics.csv").is_file():
        return TRAIN_RUN
    if _format_of(p / "config.json") == _MODEL_FORMAT:
        return MODEL
    if _format_of(p / "scores.json") == _REPORT_FORMAT:
        return REPORT
    return None


def kind_of(path: str | os.PathLike[str]) -> str | None:
    """The folder's kind: its marker's, else :func:`legacy_kind`; None for anything else."""
    p = Path(path)
    marker = p / MARKER
    if not marker.exists():
        return legacy_kind(p)
    try:
        doc = json.loads(marker.read_text(encoding="utf-8"))
        kind = doc["kind"]
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"{p}: unreadable folder marker {MARKER} ({exc})") from None
    if kind not in KINDS:
        raise InputError(f"{p}: {MARKER} names the unknown kind {kind!r} (a newer Vinci?)")
    return str(kind)


def contents(path: str | os.PathLike[str]) -> list[str]:
    """The folder's entries, less the lock file and leftover temp files (sorted)."""
    return sorted(n for n in os.listdir(path)
                  if n != LOCK_FILE and not fileio.is_leftover(n))


def _holds(kind: str | None, names: list[str]) -> str:
    if kind is not None:
        return KINDS[kind]
    shown = ", ".join(names[:3]) + (", ..." if len(names) > 3 else "")
    return f"{len(names)} other file{'s' if len(names) != 1 else ''} ({shown})"


def check(path: str | os.PathLike[str], kind: str, *, resume: bool = False,
          option: str = "--run-dir") -> None:
    """Refuse (:class:`InputError`, one line) unless ``path`` may be written as ``kind``:
    missing or empty, or (``resume``) a folder of ``kind``. Reads only."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InputError(f"{option} {p}: is a file, not a folder")
    if not p.exists():
        if resume:
            raise InputError(f"{option} {p}: no such folder (no checkpoint to continue)")
        return
    found, names = kind_of(p), contents(p)
    if resume:
        if found != kind:
            what = _holds(found, names) if names else "nothing"
            raise InputError(f"{option} {p} holds {what}, not {KINDS[kind]}")
        return
    if not names or (names == [MARKER] and found == kind):
        return
    hint = (f"; continue it with {_RESUME[kind]} {p} or choose a new folder"
            if found == kind and kind in _RESUME else "; choose an empty or new folder")
    raise InputError(f"{option} {p} already holds {_holds(found, names)}{hint}")


def mark(path: str | os.PathLike[str], kind: str) -> None:
    """Write the folder's marker (atomically) unless it has one."""
    if not (Path(path) / MARKER).exists():
        fileio.write_json(Path(path) / MARKER, {"kind": kind, "format_version": FORMAT_VERSION})


@contextlib.contextmanager
def lock(path: str | os.PathLike[str], option: str = "--run-dir") -> Iterator[None]:
    """Hold the folder's exclusive lock; :class:`FolderInUseError` when another holds it."""
    p = Path(path)
    if fcntl is None:  # pragma: no cover - Windows
        yield
        return
    fd = os.open(p / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
            who = f" (process {pid})" if pid.isdigit() else ""
            raise FolderInUseError(f"{option} {p}: another Vinci command is writing this "
                                   f"folder{who}; wait for it to finish") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        yield
    finally:
        os.close(fd)  # closing the descriptor releases the lock


@contextlib.contextmanager
def writing(path: str | os.PathLike[str], kind: str, *, resume: bool = False,
            option: str = "--run-dir", marked: bool = True) -> Iterator[Path]:
    """Claim ``path`` for writing as ``kind``: :func:`check`, create, lock, check again
    under the lock, remove leftover temp files, and write the marker (``marked=False``
    leaves that to the caller, e.g. after a resume has validated everything)."""
    p = Path(path)
    check(p, kind, resume=resume, option=option)
    p.mkdir(parents=True, exist_ok=True)
    with lock(p, option):
        check(p, kind, resume=resume, option=option)  # another writer may have been first
        fileio.remove_leftovers(p)
        if marked:
            mark(p, kind)
        yield p
