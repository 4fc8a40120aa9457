"""People as test takers: their studio Torrance sessions, scored like any subject.

``vinci torrance --people DB_OR_FILE`` reads every ``torrance`` session of a studio database
(or of its ``vinci studio export`` ndjson) and makes one :class:`PersonResponder` per
participant: the battery asks it for its responses to each item and gets the person's
drawings (oldest first), which are then scored by the same machine scoring as models and
agents (class bank, originality, flexibility, elaboration, closure).

A studio session stores the item's figure centred on the page's canvas; only its first row
(the move from the canvas origin) differs from the item's seed, so the response is the
item's seed followed by the person's rows, exactly as the battery expects.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vinci_cli import limits
from vinci_cli.creativity.items import Item, find_item
from vinci_cli.creativity.subjects import Responder, Subject
from vinci_cli.errors import DataFormatError, InputError
from vinci_cli.studio.store import Store


class PersonResponder(Responder):
    """A participant's drawings for the battery's items (nothing is drawn for them)."""

    def __init__(self, participant: str, drawings: dict[str, list[NDArray[np.float32]]],
                 source: str) -> None:
        self.subject = Subject(f"person:{participant}", "person", source, None)
        self.max_len = None
        self.model = None
        self.agent = None
        self.drawings = drawings

    def respond(self, item: Item, n: int, seed: int) -> list[NDArray[np.float32]]:
        got = self.drawings.get(item.name, [])
        if not got:
            raise InputError(f"{self.subject.name} has no response to {item.name}")
        return got[:n]

    def draw(self, seed_strokes: object, n: int, seed: int) -> list[NDArray[np.float32]]:
        raise InputError(f"{self.subject.name} is a person: Vinci does not draw for them")


def _response(item_name: str, rows: NDArray[np.float32], by: list[str]) -> NDArray[np.float32]:
    item = find_item(item_name)
    n_item = by.count("item")
    if n_item != len(item.seed) or by[:n_item] != ["item"] * n_item:
        raise DataFormatError(f"a {item_name} session does not start with the item's figure")
    return np.concatenate([item.seed.astype(np.float32), rows[n_item:]]).astype(np.float32)


def _from_db(path: Path) -> list[tuple[str, str, NDArray[np.float32], list[str]]]:
    st = Store(path)
    out = []
    for s in reversed(st.sessions(limit=10**9)):  # oldest first
        if s.mode == "torrance" and s.item:
            d = st.drawing(s.id)
            out.append((s.participant, s.item, d.strokes, d.by))
    return out


def _from_ndjson(path: Path) -> list[tuple[str, str, NDArray[np.float32], list[str]]]:
    text = limits.read_bytes(path, str(path), DataFormatError).decode("utf-8", "replace")
    out = []
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            rec = limits.load_json(line, f"{path}, line {n}", DataFormatError)
            if rec.get("mode") != "torrance" or not rec.get("item"):
                continue
            rows = np.array(rec["rows"], dtype=np.float32).reshape(-1, 3)
            by = [str(b) for b in rec["rows_by"]]
        except (json.JSONDecodeError, KeyError, TypeError, ValueError, AttributeError):
            raise DataFormatError(f"{path}, line {n}: not a vinci studio export record"
                                  ) from None
        if not np.isfinite(rows).all() or len(by) != len(rows):
            raise DataFormatError(f"{path}, line {n}: bad rows")
        out.append((str(rec.get("participant", "?")), str(rec["item"]), rows, by))
    return out


def people_responders(path: str | Path) -> list[PersonResponder]:
    """One :class:`PersonResponder` per participant with torrance sessions in ``path`` (a
    studio database, or the ``.ndjson`` of ``vinci studio export``)."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"--people {p}: no such studio database or export file")
    sessions = _from_ndjson(p) if p.suffix.lower() == ".ndjson" else _from_db(p)
    per: dict[str, dict[str, list[NDArray[np.float32]]]] = defaultdict(lambda: defaultdict(list))
    for participant, item, rows, by in sessions:
        if by.count("item") < len(by):  # something drawn after the figure
            try:
                per[participant][item].append(_response(item, rows, by))
            except InputError as exc:
                raise DataFormatError(f"--people {p}: {participant}: {exc}") from None
    if not per:
        raise InputError(f"--people {p}: no torrance session with a response in it")
    return [PersonResponder(name, dict(items), str(p)) for name, items in per.items()]


__all__ = ["PersonResponder", "people_responders"]
