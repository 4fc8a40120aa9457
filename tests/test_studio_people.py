"""`vinci torrance --people`: people's studio sessions scored like any subject."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.conftest import SHARED_MODELS
from vinci_cli.creativity.items import find_item
from vinci_cli.studio.people import people_responders
from vinci_cli.studio.store import Store, export_record

BANK = ",".join(str(SHARED_MODELS / f"{c}.gen.json") for c in ("sheep", "bird", "rabbit"))


def _placed(item):
    rows = item.seed.copy()
    rows[0, :2] += 123.0  # the studio centres the figure: only the first offset moves
    return rows


def _db(tmp_path):
    db = tmp_path / "s.sqlite"
    st = Store(db)
    zig = [[-40, -10, 0], [20, 30, 0], [20, -30, 0], [20, 30, 0], [20, -30, 1]]
    for who, items in (("kid-1", ["construction", "completion-open-circle"]),
                       ("kid-2", ["construction"])):
        for name in items:
            s = st.create_session(who, "torrance", name, _placed(find_item(name)))
            st.append(s.id, zig, "person")
    st.create_session("kid-3", "torrance", "construction", _placed(find_item("construction")))
    st.create_session("kid-4")  # a free session is not a test response
    return db


def test_people_from_a_database_and_from_its_export(tmp_path):
    db = _db(tmp_path)
    people = people_responders(db)
    assert [p.subject.name for p in people] == ["person:kid-1", "person:kid-2"]  # kid-3: empty
    item = find_item("construction")
    got = people[0].respond(item, 4, seed=0)
    assert len(got) == 1 and np.array_equal(got[0][: len(item.seed)], item.seed)
    assert len(got[0]) == len(item.seed) + 5
    with pytest.raises(Exception, match="no response to completion-open-circle"):
        people[1].respond(find_item("completion-open-circle"), 4, seed=0)
    out = tmp_path / "x.ndjson"
    st = Store(db)
    out.write_text("".join(json.dumps(export_record(st.drawing(s.id))) + "\n"
                           for s in st.sessions()))
    again = people_responders(out)
    assert sorted(p.subject.name for p in again) == ["person:kid-1", "person:kid-2"]
    assert all(np.array_equal(a, b) for p in again if p.subject.name == "person:kid-1"
               for a, b in zip(p.drawings["construction"], people[0].drawings["construction"],
                               strict=True))


def test_bad_people_inputs(tmp_path):
    with pytest.raises(Exception, match="no such studio database"):
        people_responders(tmp_path / "nope.sqlite")
    empty = tmp_path / "e.sqlite"
    Store(empty)
    with pytest.raises(Exception, match="no torrance session"):
        people_responders(empty)
    bad = tmp_path / "b.ndjson"
    bad.write_text('{"mode": "torrance", "item": "construction", "rows": "x"}\n')
    with pytest.raises(Exception, match="line 1"):
        people_responders(bad)


@pytest.mark.shared
@pytest.mark.skipif(not SHARED_MODELS.is_dir(), reason="needs the shared models")
def test_cli_torrance_scores_people(runner, tmp_path):
    from vinci_cli.cli import app

    out = tmp_path / "rep"
    r = runner.invoke(app, ["torrance", "-o", str(out), "--people", str(_db(tmp_path)),
                            "--bank", BANK, "--reference", "none", "--item", "construction",
                            "--item", "completion-open-circle", "-n", "1", "--no-png"])
    doc = json.loads((out / "scores.json").read_text())
    assert [s["name"] for s in doc["subjects"]] == ["person:kid-1", "person:kid-2"]
    assert [s["kind"] for s in doc["subjects"]] == ["person", "person"]
    assert len(doc["responses"]) == 3
    for row in doc["responses"]:
        item = find_item(row["item"])
        assert np.allclose(np.array(row["strokes"])[: row["n_seed"]], item.seed, atol=1e-3)
    # kid-2 never took the completion item: a failure, the rest is scored
    assert [(f["subject"], f["item"]) for f in doc["failures"]] == [
        ("person:kid-2", "completion-open-circle")]
    assert r.exit_code == 1 and "person:kid-1: fluency" in r.stdout
    assert (out / "index.html").is_file()
