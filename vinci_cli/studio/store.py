"""The studio's database: one SQLite file in WAL mode, every row of every session kept.

Tables (schema version :data:`SCHEMA_VERSION`, docs/studio.md):

* ``meta(key, value)``: ``schema_version``.
* ``sessions(id, participant, created, mode, item)``: a pseudonymous participant id, the
  creation time (Unix seconds), ``free`` or ``torrance`` and the Torrance item's name.
* ``rows(session, idx, dx, dy, lift, by, t, source, turn, undone)``: one stroke-3 row each,
  in drawing order; ``by`` is ``person``, ``vinci`` or ``item`` (a Torrance item's seed
  figure); ``source`` the model or agent behind Vinci's rows; ``turn`` numbers the request
  that wrote the row; ``undone`` marks rows taken back by undo or clear (they are kept,
  never deleted: nothing is lost).

Each call is one transaction on its own connection (safe from any thread); a crash leaves
either all of a request's rows or none of them.
"""

from __future__ import annotations

import re
import secrets
import sqlite3
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vinci_cli.errors import DataFormatError, InputError

SCHEMA_VERSION = 1
"""Bumped whenever a table changes; an older Vinci refuses a newer database."""

MODES = ("free", "torrance")
BY = ("person", "vinci", "item")
"""Who drew a row: the person, Vinci, or the Torrance item's seed figure."""
PARTICIPANT = re.compile(r"^[A-Za-z0-9_-]{1,40}$")
"""A pseudonymous participant id: letters, digits, ``-`` and ``_`` (never a name)."""

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS sessions (
    id TEXT PRIMARY KEY,
    participant TEXT NOT NULL,
    created REAL NOT NULL,
    mode TEXT NOT NULL CHECK (mode IN ('free', 'torrance')),
    item TEXT
);
CREATE TABLE IF NOT EXISTS rows (
    session TEXT NOT NULL REFERENCES sessions(id),
    idx INTEGER NOT NULL,
    dx REAL NOT NULL,
    dy REAL NOT NULL,
    lift INTEGER NOT NULL CHECK (lift IN (0, 1)),
    by TEXT NOT NULL CHECK (by IN ('person', 'vinci', 'item')),
    t REAL NOT NULL,
    source TEXT,
    turn INTEGER NOT NULL,
    undone INTEGER NOT NULL DEFAULT 0,
    PRIMARY KEY (session, idx)
);
"""


class SessionNotFound(InputError):
    """No session has this id."""


@dataclass(frozen=True)
class Session:
    id: str
    participant: str
    created: float
    mode: str
    item: str | None
    rows: int = 0


@dataclass(frozen=True)
class Drawing:
    """A session's live rows (undone rows left out) and who drew each."""

    session: Session
    strokes: np.ndarray
    by: list[str]
    source: list[str | None]
    t: list[float]


class Store:
    """The studio database at ``path`` (created with its tables when missing)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            with self._tx() as db:
                for statement in filter(str.strip, _SCHEMA.split(";")):
                    db.execute(statement)
                row = db.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
                if row is None:
                    db.execute("INSERT INTO meta VALUES ('schema_version', ?)",
                               (str(SCHEMA_VERSION),))
                elif int(row[0]) > SCHEMA_VERSION:
                    raise DataFormatError(f"{self.path}: studio database schema {row[0]} is "
                                          f"newer than this Vinci's ({SCHEMA_VERSION})")
        except sqlite3.DatabaseError as exc:
            raise DataFormatError(f"{self.path}: not a studio database ({exc})") from None

    @contextmanager
    def _tx(self) -> Iterator[sqlite3.Connection]:
        db = sqlite3.connect(self.path, timeout=30, isolation_level=None)
        try:
            db.execute("PRAGMA journal_mode=WAL")
            db.execute("PRAGMA synchronous=NORMAL")
            db.execute("PRAGMA foreign_keys=ON")
            db.execute("BEGIN IMMEDIATE")
            try:
                yield db
            except BaseException:
                db.execute("ROLLBACK")
                raise
            db.execute("COMMIT")
        finally:
            db.close()

    def create_session(self, participant: str | None = None, mode: str = "free",
                       item: str | None = None, seed_rows: Any = None) -> Session:
        """A new session; ``seed_rows`` (a Torrance item's figure) are stored in the same
        transaction as its first rows, ``by`` ``item``."""
        if participant is None:
            participant = "p-" + secrets.token_hex(4)
        if not PARTICIPANT.match(participant):
            raise InputError("participant: use 1-40 letters, digits, '-' or '_' (a "
                             "pseudonymous id, never a name)")
        if mode not in MODES:
            raise InputError(f"mode: must be one of {', '.join(MODES)}, got {mode!r}")
        s = Session(secrets.token_hex(8), participant, time.time(), mode, item)
        with self._tx() as db:
            db.execute("INSERT INTO sessions VALUES (?, ?, ?, ?, ?)",
                       (s.id, s.participant, s.created, s.mode, s.item))
            if seed_rows is not None and len(seed_rows):
                self._insert(db, s.id, seed_rows, "item", None, s.created)
        return s

    def _insert(self, db: sqlite3.Connection, sid: str, strokes: Any, by: str,
                source: str | None, now: float) -> None:
        nxt, turn = db.execute("SELECT coalesce(max(idx), -1) + 1, coalesce(max(turn), -1)"
                               " + 1 FROM rows WHERE session=?", (sid,)).fetchone()
        db.executemany(
            "INSERT INTO rows (session, idx, dx, dy, lift, by, t, source, turn) "
            "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
            [(sid, nxt + i, float(r[0]), float(r[1]), round(float(r[2])), by, now,
              source, turn) for i, r in enumerate(strokes)])

    def _session(self, db: sqlite3.Connection, sid: str) -> Session:
        row = db.execute("SELECT id, participant, created, mode, item, (SELECT count(*) FROM "
                         "rows WHERE session=sessions.id AND undone=0) FROM sessions "
                         "WHERE id=?", (sid,)).fetchone()
        if row is None:
            raise SessionNotFound(f"session {sid!r}: no such session")
        return Session(*row)

    def session(self, sid: str) -> Session:
        with self._tx() as db:
            return self._session(db, sid)

    def sessions(self, limit: int = 200) -> list[Session]:
        """The newest ``limit`` sessions first."""
        with self._tx() as db:
            ids = [r[0] for r in db.execute(
                "SELECT id FROM sessions ORDER BY created DESC, id LIMIT ?", (limit,))]
            return [self._session(db, i) for i in ids]

    def append(self, sid: str, strokes: Sequence[Sequence[float]] | np.ndarray, by: str,
               source: str | None = None) -> int:
        """Append rows in one transaction; return the session's live row count."""
        if by not in BY:
            raise InputError(f"by: must be one of {', '.join(BY)}, got {by!r}")
        now = time.time()
        with self._tx() as db:
            self._session(db, sid)
            self._insert(db, sid, strokes, by, source, now)
            return int(self._session(db, sid).rows)

    def undo(self, sid: str, everything: bool = False) -> int:
        """Mark the last live stroke (or, with ``everything``, all rows) undone; return the
        live row count. A stroke is the rows after the previous pen lift; a Torrance
        item's figure is never undone."""
        with self._tx() as db:
            self._session(db, sid)
            live = db.execute("SELECT idx, lift FROM rows WHERE session=? AND undone=0 "
                              "AND by != 'item' ORDER BY idx", (sid,)).fetchall()
            if live:
                first = 0
                if not everything:
                    lifts = [i for i, (_, lift) in enumerate(live[:-1]) if lift]
                    first = lifts[-1] + 1 if lifts else 0
                db.execute("UPDATE rows SET undone=1 WHERE session=? AND idx>=? AND "
                           "by != 'item'", (sid, live[first][0]))
            return int(self._session(db, sid).rows)

    def drawing(self, sid: str) -> Drawing:
        with self._tx() as db:
            s = self._session(db, sid)
            rows = db.execute("SELECT dx, dy, lift, by, source, t FROM rows WHERE session=? "
                              "AND undone=0 ORDER BY idx", (sid,)).fetchall()
        strokes = np.array([r[:3] for r in rows], dtype=np.float32).reshape(-1, 3)
        return Drawing(s, strokes, [r[3] for r in rows], [r[4] for r in rows],
                       [r[5] for r in rows])

    def export_records(self, empty: bool = False) -> Iterator[dict[str, Any]]:
        """Quick, Draw!-style records, one per session, oldest first (docs/studio.md);
        sessions with nothing drawn only with ``empty`` (a Quick, Draw! record has strokes)."""
        for s in reversed(self.sessions(limit=10**9)):
            if s.rows or empty:
                yield export_record(self.drawing(s.id))


def export_record(d: Drawing) -> dict[str, Any]:
    """A Quick, Draw!-style record of a drawing: ``drawing`` as absolute ``[[x...], [y...],
    [t_ms...]]`` strokes, ``by`` per stroke, the stroke-3 rows with ``by`` per row."""
    pts = np.cumsum(d.strokes[:, :2].astype(np.float64), axis=0) if len(d.strokes) else []
    strokes: list[list[list[float]]] = []
    by: list[str] = []
    cur: list[list[float]] = [[], [], []]
    for i in range(len(d.strokes)):
        x, y = pts[i]
        cur[0].append(round(float(x), 2))
        cur[1].append(round(float(y), 2))
        cur[2].append(round((d.t[i] - d.session.created) * 1000))
        if d.strokes[i, 2] > 0.5 or i == len(d.strokes) - 1:
            strokes.append(cur)
            by.append(d.by[i])
            cur = [[], [], []]
    return {
        "schema": f"vinci-studio/{SCHEMA_VERSION}",
        "key_id": d.session.id,
        "participant": d.session.participant,
        "timestamp": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(d.session.created)),
        "mode": d.session.mode,
        "item": d.session.item,
        "drawing": strokes,
        "by": by,
        "rows": [[float(r[0]), float(r[1]), int(r[2])] for r in d.strokes],
        "rows_by": list(d.by),
        "rows_source": list(d.source),
    }


__all__ = ["BY", "MODES", "SCHEMA_VERSION", "Drawing", "Session", "SessionNotFound", "Store",
           "export_record"]
