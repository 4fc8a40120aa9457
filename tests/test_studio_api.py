"""The studio's JSON API through an ASGI test client: every endpoint and bad input."""

from __future__ import annotations

import json
import re
import sqlite3

import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx")

from fastapi.testclient import TestClient

from vinci_cli.model import store as model_store
from vinci_cli.studio.server import MAX_BODY, create_app
from vinci_cli.studio.store import SCHEMA_VERSION, Store

needs_default = pytest.mark.skipif(not model_store.default_available(),
                                   reason="this build has no embedded default model")
STROKE = [[100, 100, 0], [10, 0, 0], [10, 5, 0], [0, 10, 1]]


@pytest.fixture
def db(tmp_path):
    return tmp_path / "studio.sqlite"


@pytest.fixture
def client(db):
    with TestClient(create_app(db)) as c:
        yield c


def new(client, **body):
    r = client.post("/api/sessions", json=body)
    assert r.status_code == 200, r.text
    return r.json()["id"]


def bad(r, status, field):
    assert r.status_code == status, r.text
    body = r.json()
    assert body["field"] == field, body
    assert "\n" not in body["error"] and body["error"]
    return body["error"]


def test_health(client):
    r = client.get("/api/health")
    assert r.status_code == 200 and r.json() == {"status": "ok"}


def test_session_strokes_and_drawing_round_trip(client):
    sid = new(client, participant="kid-07")
    r = client.post(f"/api/sessions/{sid}/strokes", json={"strokes": STROKE})
    assert r.json() == {"rows": 4}
    r = client.post(f"/api/sessions/{sid}/strokes", json={"strokes": [[5, 5, 0], [3, 3, 1]]})
    assert r.json() == {"rows": 6}
    d = client.get(f"/api/sessions/{sid}").json()
    assert d["participant"] == "kid-07" and d["mode"] == "free"
    assert d["strokes"] == [[float(v) for v in row] for row in [*STROKE, [5, 5, 0], [3, 3, 1]]]
    assert d["by"] == ["person"] * 6
    listed = client.get("/api/sessions").json()["sessions"]
    assert [(s["id"], s["rows"]) for s in listed] == [(sid, 6)]


def test_participant_is_pseudonymous_by_default(client):
    sid = new(client)
    d = client.get(f"/api/sessions/{sid}").json()
    assert re.fullmatch(r"p-[0-9a-f]{8}", d["participant"])


def test_undo_and_clear_keep_the_rows_in_the_database(client, db):
    sid = new(client)
    client.post(f"/api/sessions/{sid}/strokes", json={"strokes": STROKE})
    client.post(f"/api/sessions/{sid}/strokes", json={"strokes": [[5, 5, 0], [3, 3, 1]]})
    assert client.post(f"/api/sessions/{sid}/undo").json() == {"rows": 4}
    assert client.get(f"/api/sessions/{sid}").json()["strokes"][-1] == [0.0, 10.0, 1.0]
    assert client.post(f"/api/sessions/{sid}/clear").json() == {"rows": 0}
    with sqlite3.connect(db) as con:
        assert con.execute("SELECT count(*), sum(undone) FROM rows").fetchone() == (6, 6)


@needs_default
def test_continue_appends_vinci_rows_reproducibly(client):
    sid = new(client)
    client.post(f"/api/sessions/{sid}/strokes", json={"strokes": STROKE})
    r = client.post(f"/api/sessions/{sid}/continue", json={"max_rows": 12, "seed": 3})
    assert r.status_code == 200, r.text
    got = r.json()
    assert 1 <= len(got["strokes"]) <= 12 and got["rows"] == 4 + len(got["strokes"])
    assert got["strokes"][-1][2] == 1  # Vinci's turn ends with the pen up
    d = client.get(f"/api/sessions/{sid}").json()
    assert d["by"] == ["person"] * 4 + ["vinci"] * len(got["strokes"])
    # guided at the default's own weight for the class it drew (as vinci draw)
    from vinci_cli.model.classes import class_guidance

    w = got["guidance"]
    default = model_store.load_model("default")
    assert w == class_guidance(default, [default.config.classes.index(got["class"])], -1.0)[0]
    guided = f" w={w:g}" if w else ""
    assert d["source"][-1] == f"default:{got['class']}@0.5{guided} seed=3" and got["seed"] == 3
    # same drawing, same seed → same rows
    other = new(client)
    client.post(f"/api/sessions/{other}/strokes", json={"strokes": STROKE})
    again = client.post(f"/api/sessions/{other}/continue", json={"max_rows": 12, "seed": 3})
    assert again.json()["strokes"] == got["strokes"]


@needs_default
def test_continue_draws_the_asked_class(client):
    from vinci_cli.model.classes import class_guidance

    own = class_guidance(model_store.load_model("default:sheep"), [0], -1.0)[0]
    sid = new(client)
    r = client.post(f"/api/sessions/{sid}/continue",
                    json={"class": "sheep", "max_rows": 10, "seed": 1})
    assert r.status_code == 200, r.text
    assert r.json()["class"] == "sheep"
    assert r.json()["source"] == f"default:sheep@0.5 w={own:g} seed=1"


@needs_default
def test_continue_guidance_is_the_models_own_unless_given(client):
    from vinci_cli.model.classes import class_guidance

    own = class_guidance(model_store.load_model("default:bird"), [0], -1.0)[0]
    sid = new(client)
    got = {}
    for g in (None, 0.0, 3.0):
        body = {"class": "bird", "max_rows": 20, "seed": 4}
        if g is not None:
            body["guidance"] = g
        r = client.post(f"/api/sessions/{new(client)}/continue", json=body)
        assert r.status_code == 200, r.text
        got[g] = r.json()
    assert got[None]["guidance"] == own and got[0.0]["guidance"] == 0.0
    assert got[0.0]["source"] == "default:bird@0.5 seed=4"  # 0: plain sampling
    assert got[3.0]["source"] == "default:bird@0.5 w=3 seed=4"
    assert got[0.0]["strokes"] != got[3.0]["strokes"]  # guidance changes the drawing
    bad = client.post(f"/api/sessions/{sid}/continue", json={"guidance": -1})
    assert bad.status_code == 422 and bad.json()["field"] == "guidance"


@needs_default
def test_continue_on_an_empty_drawing_is_seeded_even_without_a_seed(client):
    sid = new(client)
    r = client.post(f"/api/sessions/{sid}/continue", json={"max_rows": 5})
    assert r.status_code == 200, r.text
    seed = r.json()["seed"]
    assert client.post(f"/api/sessions/{sid}/continue").status_code == 200  # no body
    assert client.get(f"/api/sessions/{sid}").json()["source"][0].endswith(f" seed={seed}")
    again = client.post(f"/api/sessions/{new(client)}/continue",
                        json={"max_rows": 5, "seed": seed})
    assert again.json()["strokes"] == r.json()["strokes"]


@pytest.mark.parametrize("body, field", [
    ({"class": "cat"}, "class"),
    ({"model": "no-such-model"}, "model"),
    ({"model": "../etc/passwd"}, "model"),
    ({"temperature": 0}, "temperature"),
    ({"temperature": "hot"}, "temperature"),
    ({"max_rows": 0}, "max_rows"),
    ({"max_rows": 10**6}, "max_rows"),
    ({"seed": -1}, "seed"),
    ({"colour": "red"}, "colour"),
])
def test_bad_continue_names_the_field_and_changes_nothing(client, body, field):
    sid = new(client)
    client.post(f"/api/sessions/{sid}/strokes", json={"strokes": STROKE})
    bad(client.post(f"/api/sessions/{sid}/continue", json=body), 422, field)
    assert client.get(f"/api/sessions/{sid}").json()["by"] == ["person"] * 4


@pytest.mark.parametrize("payload, field", [
    ('{"strokes": [[1, 2, 0]', "body"),  # malformed JSON
    ('{"strokes": [[NaN, 2, 0]]}', "strokes.0.0"),
    ('{"strokes": [[1, Infinity, 0]]}', "strokes.0.1"),
    ('{"strokes": [[1e9, 2, 0]]}', "strokes.0.0"),
    ('{"strokes": [[1, 2, 7]]}', "strokes.0.2"),
    ('{"strokes": [[1, 2]]}', "strokes.0.2"),  # the lift is missing
    ('{"strokes": []}', "strokes"),
    ('{"strokes": "abc"}', "strokes"),
    ('{}', "strokes"),
    ('[' * 100 + ']' * 100, "body"),
])
def test_bad_strokes_are_refused_and_change_nothing(client, payload, field):
    sid = new(client)
    client.post(f"/api/sessions/{sid}/strokes", json={"strokes": STROKE})
    r = client.post(f"/api/sessions/{sid}/strokes", content=payload,
                    headers={"Content-Type": "application/json"})
    bad(r, 422, field)
    assert len(client.get(f"/api/sessions/{sid}").json()["strokes"]) == 4
    assert client.get("/api/health").json() == {"status": "ok"}


def test_too_many_rows_and_a_body_over_the_limit(client, monkeypatch):
    sid = new(client)
    monkeypatch.setenv("VINCI_MAX_ROWS", "5")
    bad(client.post(f"/api/sessions/{sid}/strokes", json={"strokes": [[1, 1, 0]] * 6}),
        422, "strokes")
    client.post(f"/api/sessions/{sid}/strokes", json={"strokes": STROKE})
    bad(client.post(f"/api/sessions/{sid}/strokes", json={"strokes": STROKE}), 422, "strokes")
    big = json.dumps({"strokes": [[1, 1, 0]] * (MAX_BODY // 8)})
    bad(client.post(f"/api/sessions/{sid}/strokes", content=big,
                    headers={"Content-Type": "application/json"}), 413, "body")
    assert len(client.get(f"/api/sessions/{sid}").json()["strokes"]) == 4


def test_unknown_session_and_bad_new_session(client):
    bad(client.get("/api/sessions/nope"), 404, "id")
    bad(client.post("/api/sessions/nope/strokes", json={"strokes": STROKE}), 404, "id")
    bad(client.post("/api/sessions/nope/continue", json={}), 404, "id")
    bad(client.get("/api/sessions/nope/export.svg"), 404, "id")
    bad(client.post("/api/sessions", json={"participant": "Jane Doe"}), 422, "participant")
    bad(client.post("/api/sessions", json={"mode": "battle"}), 422, "mode")
    bad(client.post("/api/sessions", json={"mode": "torrance"}), 422, "item")
    bad(client.post("/api/sessions", json={"mode": "torrance", "item": "nope"}), 422, "item")
    assert client.get("/api/sessions").json() == {"sessions": []}


def test_torrance_session_names_its_item(client):
    sid = new(client, mode="torrance", item="construction")
    d = client.get(f"/api/sessions/{sid}").json()
    assert (d["mode"], d["item"]) == ("torrance", "construction")


def test_exports(client):
    sid = new(client)
    bad(client.get(f"/api/sessions/{sid}/export.svg"), 409, "id")
    client.post(f"/api/sessions/{sid}/strokes", json={"strokes": STROKE})
    svg = client.get(f"/api/sessions/{sid}/export.svg")
    assert svg.status_code == 200 and svg.text.lstrip().startswith("<")
    from xml.etree import ElementTree

    paths = ElementTree.fromstring(svg.text).findall(".//{http://www.w3.org/2000/svg}path")
    assert [p.get("stroke") for p in paths] == ["#111111"]
    assert paths[0].get("d").count("L") == 3
    png = client.get(f"/api/sessions/{sid}/export.png")
    assert png.content[:8] == b"\x89PNG\r\n\x1a\n"
    rec = client.get(f"/api/sessions/{sid}/export.json").json()
    assert rec["by"] == ["person"] and rec["drawing"][0][0] == [100.0, 110.0, 120.0, 120.0]
    gcode = client.get(f"/api/sessions/{sid}/export.gcode?paper=A5&pen=servo").text
    assert "M3 S1000" in gcode and "paper A5 148 x 210 mm" in gcode
    assert client.get(f"/api/sessions/{sid}/export.hpgl").text.startswith("IN;")
    bad(client.get(f"/api/sessions/{sid}/export.gcode?paper=B9"), 422, "paper")
    bad(client.get(f"/api/sessions/{sid}/export.docx"), 404, "format")


def test_page_and_static_files_are_served_by_the_package(client):
    page = client.get("/")
    assert page.status_code == 200 and "<canvas" in page.text
    assert "http" not in re.sub(r"<!doctype[^>]*>", "", page.text)  # nothing from a CDN
    js = client.get("/static/app.js")
    assert js.status_code == 200 and "pointerdown" in js.text
    assert "touch-action: none" in client.get("/static/app.css").text
    bad(client.get("/static/../server.py"), 404, "path")
    bad(client.get("/static/nope.js"), 404, "path")


def test_token_guards_every_request(db):
    token = "t" * 32
    with TestClient(create_app(db, token)) as c:
        bad(c.get("/api/health"), 401, "token")
        bad(c.get("/"), 401, "token")
        bad(c.get("/api/health", headers={"X-Vinci-Token": "wrong"}), 401, "token")
        assert c.get("/api/health", headers={"X-Vinci-Token": token}).status_code == 200
        first = c.get(f"/?token={token}")
        assert first.status_code == 200 and "vinci_token" in first.headers["set-cookie"]
        assert c.get("/api/health").status_code == 200  # the cookie now


def test_store_is_wal_and_versioned(db):
    Store(db)
    with sqlite3.connect(db) as con:
        assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert con.execute("SELECT value FROM meta").fetchone()[0] == str(SCHEMA_VERSION)
        con.execute("UPDATE meta SET value='99'")
    from vinci_cli.errors import DataFormatError

    with pytest.raises(DataFormatError, match="newer"):
        Store(db)


def test_not_a_database(tmp_path):
    from vinci_cli.errors import DataFormatError

    p = tmp_path / "x.sqlite"
    p.write_bytes(b"hello, this is not sqlite" * 100)
    with pytest.raises(DataFormatError, match="not a studio database"):
        Store(p)


def test_cli_export_writes_quickdraw_records(runner, tmp_path):
    from vinci_cli.cli import app
    from vinci_cli.sketch.formats import read_ndjson

    db = tmp_path / "s.sqlite"
    st = Store(db)
    a = st.create_session("kid-1")
    st.append(a.id, STROKE, "person")
    st.append(a.id, [[5, 5, 0], [1, 2, 1]], "vinci", "default@0.5")
    st.create_session("kid-2")
    out = tmp_path / "sessions.ndjson"
    r = runner.invoke(app, ["studio", "export", "--db", str(db), "-o", str(out)])
    assert r.exit_code == 0, r.output
    lines = [json.loads(x) for x in out.read_text().splitlines()]
    assert [x["participant"] for x in lines] == ["kid-1"]
    assert "1 empty session(s) left out" in r.output
    assert lines[0]["by"] == ["person", "vinci"] and lines[0]["schema"] == "vinci-studio/1"
    assert lines[0]["drawing"][1][:2] == [[125.0, 126.0], [120.0, 122.0]]
    # the records read back as Quick, Draw! drawings
    recs = read_ndjson(out)
    assert len(recs[0].strokes) == 6
    r = runner.invoke(app, ["studio", "export", "--db", str(db), "-o", str(out), "--empty"])
    assert [json.loads(x)["participant"] for x in out.read_text().splitlines()] == [
        "kid-1", "kid-2"]
    r = runner.invoke(app, ["studio", "export", "--db", str(tmp_path / "nope.sqlite"),
                            "-o", str(out)])
    assert r.exit_code == 2 and "no such studio database" in r.output


@needs_default
def test_concurrent_continuations_on_one_session_are_serialised(db):
    import asyncio

    import httpx

    app = create_app(db)

    async def go():
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://studio") as c:
            async def session():
                sid = (await c.post("/api/sessions", json={})).json()["id"]
                await c.post(f"/api/sessions/{sid}/strokes", json={"strokes": STROKE})
                return sid

            def cont(sid, seed):
                return c.post(f"/api/sessions/{sid}/continue",
                              json={"max_rows": 20, "seed": seed})

            both = await session()
            await asyncio.gather(cont(both, 1), cont(both, 2))
            orders = []
            for first, second in ((1, 2), (2, 1)):
                sid = await session()
                await cont(sid, first)
                await cont(sid, second)
                orders.append((await c.get(f"/api/sessions/{sid}")).json()["strokes"])
            return (await c.get(f"/api/sessions/{both}")).json()["strokes"], orders

    got, orders = asyncio.run(go())
    assert got in orders, "two continuations read the same drawing (no per-session lock)"


def test_loopback_answers_only_loopback_host_names(db):
    from vinci_cli.studio.server import LOOPBACK_HOSTS

    with TestClient(create_app(db, hosts=LOOPBACK_HOSTS), base_url="http://127.0.0.1:8765") as c:
        assert c.get("/api/health").status_code == 200
        bad(c.get("/api/health", headers={"Host": "evil.example:8765"}), 403, "host")
        assert c.get("/api/health", headers={"Host": "localhost:8765"}).status_code == 200


def test_torrance_item_figure_is_stored_kept_through_undo_and_scored(client):
    import numpy as np

    items = client.get("/api/items").json()["items"]
    assert {i["activity"] for i in items} == {"construction", "completion", "repeated"}
    name = next(i["name"] for i in items if i["activity"] == "completion")
    sid = new(client, mode="torrance", item=name)
    d = client.get(f"/api/sessions/{sid}").json()
    n_seed = len(d["by"])
    assert n_seed > 3 and set(d["by"]) == {"item"}
    # the figure is centred on the 800x600 canvas
    pts = np.cumsum(np.array(d["strokes"])[:, :2], axis=0)
    assert np.allclose((pts.min(0) + pts.max(0)) / 2, [400, 300], atol=1)
    empty = client.get(f"/api/sessions/{sid}/score").json()
    assert empty["builds_on_seed"] is False and empty["closure"]["score"] == 2
    # a stroke across the figure's middle builds on it
    x0, y0 = pts[-1]
    stroke = [[400 - x0 - 60, 300 - y0, 0], [60, 0, 0], [60, 0, 1]]
    client.post(f"/api/sessions/{sid}/strokes", json={"strokes": stroke})
    scored = client.get(f"/api/sessions/{sid}/score").json()
    assert scored["touches_seed"] is True and scored["new_ink"] > 100
    assert "not built" in scored["not_scored"]
    assert client.post(f"/api/sessions/{sid}/undo").json() == {"rows": n_seed}
    assert client.post(f"/api/sessions/{sid}/clear").json() == {"rows": n_seed}
    bad(client.get(f"/api/sessions/{new(client)}/score"), 409, "id")
    bad(client.post("/api/sessions", json={"item": "construction"}), 422, "item")


def test_svg_export_colours_each_line_by_its_drawer():
    import numpy as np

    from vinci_cli.studio.server import svg_by

    rows = np.array([[0, 0, 0], [10, 0, 0], [10, 0, 0], [0, 10, 1], [5, 5, 0], [5, 0, 1]],
                    dtype=np.float32)
    by = ["person", "person", "vinci", "vinci", "vinci", "vinci"]
    svg = svg_by(rows, by)
    strokes = re.findall(r'd="([^"]+)" stroke="([^"]+)"', svg)
    # person: 0→1; vinci continues the same stroke 1→2→3; then vinci's own stroke 4→5
    assert [(d.count("L"), c) for d, c in strokes] == [(1, "#111111"), (2, "#d62728"),
                                                       (1, "#d62728")]
    import io

    from PIL import Image

    from vinci_cli.studio.server import png_by

    img = np.asarray(Image.open(io.BytesIO(png_by(rows, by))).convert("RGB")).astype(int)
    red = (img[..., 0] > 150) & (img[..., 1] < 90)
    black = img.sum(axis=-1) < 150
    assert red.sum() > 100 and black.sum() > 100


def test_an_internal_error_is_a_json_500_and_the_server_stays_up(db, monkeypatch):
    from vinci_cli.studio import store as studio_store

    def boom(self, sid):
        raise RuntimeError("disk on fire\nsecond line")

    monkeypatch.setattr(studio_store.Store, "drawing", boom)
    with TestClient(create_app(db), raise_server_exceptions=False) as c:
        r = c.get("/api/sessions/x")
        assert r.status_code == 500
        assert r.json() == {"error": "internal error: RuntimeError: disk on fire second line",
                            "field": None}
        assert c.get("/api/health").json() == {"status": "ok"}


def test_continue_with_a_store_model_but_never_a_path(client, shared_models, tmp_path,
                                                      monkeypatch):
    model_store.import_model(shared_models / "sheep.gen.json", name="sheep")
    sid = new(client)
    client.post(f"/api/sessions/{sid}/strokes", json={"strokes": STROKE})
    r = client.post(f"/api/sessions/{sid}/continue",
                    json={"model": "sheep", "max_rows": 8, "seed": 2, "temperature": 0.3})
    assert r.status_code == 200, r.text
    assert r.json()["source"] == "sheep@0.3 seed=2" and r.json()["guidance"] == 0.0
    # a one-class model has nothing to guide against: asking for guidance names the field
    r = client.post(f"/api/sessions/{sid}/continue", json={"model": "sheep", "guidance": 1})
    assert r.status_code == 422 and r.json()["field"] == "guidance"
    # a model directory in the server's working directory is not a store model
    (tmp_path / "cwdmodel").mkdir()
    monkeypatch.chdir(tmp_path)
    bad(client.post(f"/api/sessions/{sid}/continue", json={"model": "cwdmodel"}), 422, "model")
