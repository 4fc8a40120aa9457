"""The studio's web app (FastAPI): the page, the JSON API, the exports.

Every request body is a pydantic model; bad input is a 4xx JSON ``{"error", "field"}`` and
changes nothing. Model inference runs in a worker thread (never on the event loop), and the
continuations of one session are serialised by a per-session lock. With a ``token`` every
request must carry it (``?token=``, the ``X-Vinci-Token`` header or the cookie the page
gets on its first visit), as Jupyter does.
"""

from __future__ import annotations

import asyncio
import io
import secrets
import threading
import weakref
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import torch
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from PIL import Image, ImageDraw
from pydantic import BaseModel, ConfigDict, Field, field_validator
from starlette.exceptions import HTTPException as StarletteHTTPException

from vinci_cli import limits
from vinci_cli.creativity.items import Item, battery, find_item
from vinci_cli.creativity.measures import ScoringConfig, builds_on_seed, premature_closure
from vinci_cli.creativity.recogniser import load_recogniser
from vinci_cli.errors import InputError, VinciError, describe_error, one_line
from vinci_cli.model import store as model_store
from vinci_cli.model.classes import (
    DEFAULT_GUIDANCE,
    all_classes,
    class_guidance,
    fit_labels,
    random_labels,
)
from vinci_cli.model.sampling import sample
from vinci_cli.model.scoring import ScoringBank
from vinci_cli.seeding import make_rng, torch_generator
from vinci_cli.sketch.formats import MAX_OFFSET
from vinci_cli.sketch.plotter import make_plot_style, render_gcode, render_hpgl
from vinci_cli.studio.store import SessionNotFound, Store, export_record

STATIC = resources.files("vinci_cli.studio") / "static"
MAX_BODY = 1 << 20
"""Bytes of a request body (a stroke batch of ~20,000 rows fits)."""
CONTEXT_ROWS = 250
"""The last rows of a drawing that the model reads before it continues."""
FIT_ROWS = 60
"""The last rows that the likelihood fit reads when the recogniser names no class of the
model: every class model scores every row (24 × 250 rows took ~2 s of a core, 60 ~0.4 s)."""
DEFAULT_MAX_ROWS = 30
TOKEN_COOKIE = "vinci_token"

Offset = Annotated[float, Field(allow_inf_nan=False, ge=-MAX_OFFSET, le=MAX_OFFSET)]


class _Body(BaseModel):
    model_config = ConfigDict(extra="forbid", populate_by_name=True)


class NewSession(_Body):
    participant: str | None = Field(None, pattern=r"^[A-Za-z0-9_-]{1,40}$")
    mode: Literal["free", "torrance"] = "free"
    item: str | None = Field(None, max_length=80)


class Strokes(_Body):
    strokes: list[tuple[Offset, Offset, Literal[0, 1]]] = Field(min_length=1)

    @field_validator("strokes")
    @classmethod
    def _bounded(cls, v: list[Any]) -> list[Any]:
        bad = limits.over("sketch_rows", len(v), "strokes", what="rows")
        if bad is not None:
            raise ValueError(str(bad))
        return v


class Continue(_Body):
    model: str = Field("default", min_length=1, max_length=80)
    class_: str | None = Field(None, alias="class", max_length=80)
    temperature: float = Field(0.5, gt=0, le=2, allow_inf_nan=False)
    max_rows: int = Field(DEFAULT_MAX_ROWS, ge=1, le=500)
    seed: int | None = Field(None, ge=0, le=2**63 - 1)
    guidance: float | None = Field(None, ge=0, le=10, allow_inf_nan=False)
    """Class guidance weight (``sampling.sample(guide=)``): None = the model's own weight for
    the class drawn, as ``vinci draw`` (``classes.class_guidance``); 0 = plain sampling."""


CANVAS = (800.0, 600.0)
"""The page's canvas in pixels: a Torrance item's figure is centred on it."""


def placed_seed(item: Item) -> np.ndarray:
    """The item's seed rows moved so that the figure is centred on the canvas."""
    rows = np.array(item.seed, dtype=np.float32).reshape(-1, 3)
    if len(rows):
        pts = np.cumsum(rows[:, :2].astype(np.float64), axis=0)
        centre = (pts.min(axis=0) + pts.max(axis=0)) / 2
        rows[0, :2] += (np.array(CANVAS) / 2 - centre).astype(np.float32)
    return rows


def geometric_scores(item: Item, strokes: np.ndarray, n_seed: int) -> dict[str, Any]:
    """The bank-free half of the battery's machine scoring of one person's response."""
    config = ScoringConfig()
    geo = builds_on_seed(strokes, n_seed, config)
    out: dict[str, Any] = {"item": item.name, "activity": item.activity,
                           "new_ink": round(geo.new_ink, 1), "enough_ink": geo.enough_ink,
                           "touches_seed": geo.touches, "builds_on_seed": geo.ok}
    if item.gap is not None:
        shift = placed_seed(item)[0, :2] - np.asarray(item.seed[0, :2])
        gap = tuple(np.asarray(g) + shift for g in item.gap)
        c = premature_closure(strokes, n_seed, gap, config)
        out["closure"] = {"score": c.score, "reason": c.reason}
    out["not_scored"] = ("recognisability, originality, flexibility and elaboration need the "
                         "class bank: not built for people yet")
    return out


BY_COLORS = {"person": "#111111", "vinci": "#d62728", "item": "#8a8a8a"}
"""The page's colours: the person, Vinci, a Torrance item's figure."""


def runs_by(strokes: np.ndarray, by: list[str], size: float = 512, border: float = 16
            ) -> tuple[list[tuple[str, np.ndarray]], float, float]:
    """The drawing's pen-down runs, cut where the drawer changes, fitted into ``size`` px:
    ``([(who, points)], width, height)``. The line into point i is drawn by row i (when row
    i-1 left the pen down), so it is in row i's drawer's colour, as on the page."""
    pts = np.cumsum(strokes[:, :2].astype(np.float64), axis=0)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    scale = (size - 2 * border) / max(float((hi - lo).max()), 1e-9)
    w, h = (hi - lo) * scale + 2 * border
    q = (pts - lo) * scale + border
    runs: list[tuple[str, list[int]]] = []
    for i in range(1, len(strokes)):
        if strokes[i - 1, 2] > 0.5:
            continue
        if runs and runs[-1][1][-1] == i - 1 and runs[-1][0] == by[i]:
            runs[-1][1].append(i)
        else:
            runs.append((by[i], [i - 1, i]))
    return [(who, q[idx]) for who, idx in runs], float(w), float(h)


def svg_by(strokes: np.ndarray, by: list[str]) -> str:
    """An SVG of a drawing with each line in its drawer's colour (the page's colours)."""
    runs, w, h = runs_by(strokes, by)
    paths = []
    for who, run in runs:
        d = "M" + " L".join(f"{x:.1f},{y:.1f}" for x, y in run)
        paths.append(f'<path d="{d}" stroke="{BY_COLORS.get(who, "#111111")}"/>')
    return (f'<svg xmlns="http://www.w3.org/2000/svg" width="{w:.0f}" height="{h:.0f}" '
            f'viewBox="0 0 {w:.1f} {h:.1f}"><rect width="100%" height="100%" fill="#fff"/>'
            '<g fill="none" stroke-width="3.5" stroke-linecap="round" '
            f'stroke-linejoin="round">{"".join(paths)}</g></svg>\n')


def png_by(strokes: np.ndarray, by: list[str]) -> bytes:
    """The PNG of :func:`svg_by` (drawn at 4x, downsampled: smooth lines)."""
    k = 4
    runs, w, h = runs_by(strokes, by)
    img = Image.new("RGB", (max(round(w), 1) * k, max(round(h), 1) * k), "#ffffff")
    draw = ImageDraw.Draw(img)
    for who, run in runs:
        draw.line([(x * k, y * k) for x, y in run], fill=BY_COLORS.get(who, "#111111"),
                  width=round(3.5 * k), joint="curve")
    img = img.reduce(k)  # an exact 4x4 box average (docs/benchmarks.md: 13x faster)
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()


class ApiError(Exception):
    """A 4xx answer naming the field at fault."""

    def __init__(self, status: int, field: str, message: str) -> None:
        super().__init__(message)
        self.status, self.field, self.message = status, field, one_line(message)


def _error(status: int, field: str | None, message: str) -> JSONResponse:
    return JSONResponse({"error": one_line(message), "field": field}, status_code=status)


class Models:
    """Loaded models by name (store names and ``default`` only: a web client never names a
    file path), loaded once each, in the worker thread that first needs them."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._loaded: dict[str, Any] = {}
        self._extra: dict[str, Any] = {}

    def get(self, name: str) -> Any:
        spec: str | Path = name
        if name != "default":
            try:
                model_store.check_name(name)
            except VinciError as exc:
                raise ApiError(422, "model", str(exc)) from None
            spec = model_store.models_dir() / name  # the store only, never the cwd
            if not spec.is_dir():
                raise ApiError(422, "model", f"model {name!r}: not in the model store (import "
                               "one with `vinci models import` or `vinci models pull`)")
        with self._lock:
            if name not in self._loaded:
                try:
                    self._loaded[name] = model_store.load_model(spec)
                except VinciError as exc:
                    raise ApiError(422, "model", str(exc)) from None
            return self._loaded[name]

    def class_bank(self, name: str, model: Any) -> Any:
        """The likelihood bank of a class model's classes (bound once, float32): binding
        24 classes and their bank at every turn cost time and left the server's memory
        growing."""
        with self._lock:
            key = f"bank:{name}"
            if key not in self._extra:
                self._extra[key] = ScoringBank(all_classes(model), dtype=torch.float32)
            return self._extra[key]

    def guide(self, name: str, model: Any) -> Any:
        """The mean-class model that class guidance pushes ``name``'s drawings away from
        (bound once), or None for a model without classes."""
        with self._lock:
            key = f"guide:{name}"
            if key not in self._extra:
                try:
                    self._extra[key] = model_store.load_guide(name, model)
                except InputError:  # no classes: nothing to guide against
                    self._extra[key] = None
            return self._extra[key]

    def recogniser(self) -> Any:
        """The embedded recogniser (loaded once), or None where none is installed."""
        with self._lock:
            if "recogniser" not in self._extra:
                try:
                    self._extra["recogniser"] = load_recogniser()
                except VinciError:
                    self._extra["recogniser"] = None
            return self._extra["recogniser"]


def _continue(models: Models, strokes: np.ndarray, body: Continue
              ) -> tuple[np.ndarray, str | None, float]:
    """Vinci's new rows after ``strokes``, the class drawn, if the model has classes, and
    the class guidance weight it drew with (runs in a worker thread)."""
    model = models.get(body.model)
    classes = model.config.classes
    if body.class_ is not None and not classes:
        raise ApiError(422, "class", f"model {body.model!r} is not class-conditional (one "
                       "class per model: pick the class by the 'model' field)")
    if body.class_ is not None and body.class_ not in classes:
        raise ApiError(422, "class", f"model {body.model!r} has no class {body.class_!r} "
                       f"(it has {', '.join(classes)})")
    context = strokes[-CONTEXT_ROWS:]
    if len(context) and context[-1, 2] < 0.5:
        context = context.copy()
        context[-1, 2] = 1.0
    assert body.seed is not None
    rng = make_rng(body.seed)
    seed = int(rng.integers(0, 2**31 - 1))
    labels = None
    if classes:
        labels = ([classes.index(body.class_)] if body.class_ is not None
                  else _fitting_class(models, body.model, model, context, rng))
    guide = models.guide(body.model, model) if body.guidance != 0 else None
    if guide is None and body.guidance:
        raise ApiError(422, "guidance", f"model {body.model!r} has no classes: class guidance "
                       "needs a class-conditional model (such as default)")
    w = 0.0
    if guide is not None:
        w = (float(body.guidance) if body.guidance is not None
             else class_guidance(model, labels or [0], DEFAULT_GUIDANCE)[0])
    out = sample(model, 1, seed_strokes=context, temperature=body.temperature,
                 max_len=body.max_rows, labels=labels, generator=torch_generator(seed),
                 guide=guide if w else None, guidance=w)[0]
    new = np.array(out[len(context):], dtype=np.float32).reshape(-1, 3)
    if len(new):
        new[:, 2] = (new[:, 2] > 0.5).astype(np.float32)
        new[-1, 2] = 1.0  # Vinci's turn ends with its pen lifted
    return new, (classes[labels[0]] if labels else None), w


def _fitting_class(models: Models, name: str, model: Any, context: np.ndarray,
                   rng: np.random.Generator) -> list[int]:
    """No class asked: what the drawing looks like to the recogniser, when it names one of
    the model's classes; else the best likelihood fit to the last FIT_ROWS rows; a random
    class on a blank page."""
    classes = model.config.classes
    recogniser = models.recogniser() if len(context) else None
    if recogniser is not None:
        verdict = recogniser.classify([context])[0]
        if verdict.recognized and verdict.label in classes:
            return [classes.index(verdict.label)]
    if not len(context):
        return random_labels(model, 1, rng)
    return [fit_labels(model, context[-FIT_ROWS:], bank=models.class_bank(name, model))]


class _Guard:
    """ASGI middleware: the token (when set), then the body limits, before any route runs."""

    def __init__(self, app: Any, token: str | None, hosts: frozenset[str] | None) -> None:
        self.app, self.token, self.hosts = app, token, hosts

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        request = Request(scope)
        fresh = False
        if self.hosts is not None and request.url.hostname not in self.hosts:
            # a page on another site resolving its own name to 127.0.0.1 (DNS rebinding)
            await _error(403, "host", f"host {request.url.hostname!r} is not this studio's "
                         "address")(scope, receive, send)
            return
        if self.token is not None:
            query = request.query_params.get("token")
            given = (query or request.headers.get("x-vinci-token")
                     or request.cookies.get(TOKEN_COOKIE) or "")
            if not secrets.compare_digest(given.encode(), self.token.encode()):
                await _error(401, "token", "this studio needs the token printed in its "
                             "start-up URL (?token=...)")(scope, receive, send)
                return
            fresh = query is not None
        size = request.headers.get("content-length")
        if size is not None and (not size.isdigit() or int(size) > MAX_BODY):
            await _error(413, "body", f"request body over the limit of {MAX_BODY} bytes"
                         )(scope, receive, send)
            return
        if scope["method"] in ("POST", "PUT", "PATCH"):
            chunks, got, more = [], 0, True
            while more:
                message = await receive()
                if message["type"] != "http.request":
                    return  # the client went away
                chunk = message.get("body", b"")
                got += len(chunk)
                if got > MAX_BODY:
                    await _error(413, "body", f"request body over the limit of {MAX_BODY} "
                                 "bytes")(scope, receive, send)
                    return
                chunks.append(chunk)
                more = message.get("more_body", False)
            body = b"".join(chunks)
            deep = limits.over("json_depth", limits.json_depth(body), "body",
                               what="levels of nesting")
            if deep is not None:
                await _error(422, "body", str(deep))(scope, receive, send)
                return
            sent = False

            async def receive() -> dict[str, Any]:
                nonlocal sent
                if sent:
                    return {"type": "http.disconnect"}
                sent = True
                return {"type": "http.request", "body": body, "more_body": False}

        if fresh:
            cookie = f"{TOKEN_COOKIE}={self.token}; HttpOnly; SameSite=Strict; Path=/"
            inner_send = send

            async def send(message: dict[str, Any]) -> None:
                if message["type"] == "http.response.start":
                    message.setdefault("headers", [])
                    message["headers"] = [*message["headers"],
                                          (b"set-cookie", cookie.encode())]
                await inner_send(message)

        await self.app(scope, receive, send)


LOOPBACK_HOSTS = frozenset({"127.0.0.1", "localhost", "::1", "[::1]"})


def create_app(db: str | Path, token: str | None = None,
               hosts: frozenset[str] | None = None) -> FastAPI:
    """The studio app on the database ``db``; ``token`` (when given) guards every request;
    ``hosts`` (when given) are the only ``Host`` names answered (loopback: no DNS rebinding)."""
    app = FastAPI(title="Vinci studio", docs_url=None, redoc_url=None, openapi_url=None)
    app.state.store = Store(db)
    app.state.models = Models()
    # Weak: a session's lock lives while a request holds or awaits it (no growth per id).
    locks: weakref.WeakValueDictionary[str, asyncio.Lock] = weakref.WeakValueDictionary()

    def lock_of(sid: str) -> asyncio.Lock:
        lock = locks.get(sid)
        if lock is None:
            lock = locks[sid] = asyncio.Lock()
        return lock

    app.add_middleware(_Guard, token=token, hosts=hosts)

    @app.exception_handler(RequestValidationError)
    async def bad_request(request: Request, exc: RequestValidationError) -> JSONResponse:
        err = exc.errors()[0] if exc.errors() else {"loc": (), "msg": "invalid request"}
        loc = [str(p) for p in err.get("loc", ()) if p != "body"]
        field = ".".join(loc) or "body"
        if err.get("type") == "json_invalid":
            field = "body"
        msg = str(err.get("msg", "invalid"))
        return _error(422, field, f"{field}: {msg}")

    @app.exception_handler(ApiError)
    async def api_error(request: Request, exc: ApiError) -> JSONResponse:
        return _error(exc.status, exc.field, exc.message)

    @app.exception_handler(InputError)
    async def input_error(request: Request, exc: InputError) -> JSONResponse:
        return _error(422, "body", str(exc))

    @app.exception_handler(Exception)
    async def internal(request: Request, exc: Exception) -> JSONResponse:
        return _error(500, None, f"internal error: {describe_error(exc)}")

    @app.exception_handler(SessionNotFound)
    async def not_found(request: Request, exc: SessionNotFound) -> JSONResponse:
        return _error(404, "id", str(exc))

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        return _error(exc.status_code, "path" if exc.status_code == 404 else None,
                      str(exc.detail))

    st: Store = app.state.store

    async def _room(sid: str, more: int, field: str) -> None:
        have = (await asyncio.to_thread(st.session, sid)).rows
        bad = limits.over("sketch_rows", have + more, f"{field}: session {sid} with {have} rows "
                          f"plus {more}", what="rows")
        if bad is not None:
            raise ApiError(422, field, str(bad))

    @app.get("/api/health")
    async def health() -> dict[str, str]:
        return {"status": "ok"}

    @app.post("/api/sessions")
    async def new_session(body: NewSession) -> dict[str, Any]:
        seed = None
        if body.mode == "torrance":
            if body.item is None:
                raise ApiError(422, "item", "item: a torrance session names its item")
            try:
                seed = placed_seed(find_item(body.item))
            except VinciError as exc:
                raise ApiError(422, "item", f"item: {exc}") from None
        elif body.item is not None:
            raise ApiError(422, "item", "item: only a torrance session has an item")
        s = await asyncio.to_thread(st.create_session, body.participant, body.mode, body.item,
                                    seed)
        return {"id": s.id, "participant": s.participant}

    @app.get("/api/items")
    async def items() -> dict[str, Any]:
        return {"items": [{"name": i.name, "activity": i.activity,
                           "description": i.description} for i in battery("B")]}

    @app.get("/api/sessions/{sid}/score")
    async def score(sid: str) -> dict[str, Any]:
        d = await asyncio.to_thread(st.drawing, sid)
        if d.session.mode != "torrance" or d.session.item is None:
            raise ApiError(409, "id", f"session {sid!r} is not a torrance session")
        n_seed = d.by.count("item")
        return await asyncio.to_thread(geometric_scores, find_item(d.session.item),
                                       d.strokes, n_seed)

    @app.get("/api/sessions")
    async def list_sessions() -> dict[str, Any]:
        rows = await asyncio.to_thread(st.sessions)
        return {"sessions": [{"id": s.id, "participant": s.participant, "created": s.created,
                              "mode": s.mode, "item": s.item, "rows": s.rows} for s in rows]}

    @app.get("/api/sessions/{sid}")
    async def get_session(sid: str) -> dict[str, Any]:
        d = await asyncio.to_thread(st.drawing, sid)
        return {"id": sid, "participant": d.session.participant, "mode": d.session.mode,
                "item": d.session.item, "created": d.session.created,
                "strokes": d.strokes.tolist(), "by": d.by, "source": d.source}

    @app.post("/api/sessions/{sid}/strokes")
    async def add_strokes(sid: str, body: Strokes) -> dict[str, int]:
        async with lock_of(sid):
            await _room(sid, len(body.strokes), "strokes")
            n = await asyncio.to_thread(st.append, sid, body.strokes, "person")
        return {"rows": n}

    @app.post("/api/sessions/{sid}/undo")
    async def undo(sid: str) -> dict[str, int]:
        async with lock_of(sid):
            return {"rows": await asyncio.to_thread(st.undo, sid)}

    @app.post("/api/sessions/{sid}/clear")
    async def clear(sid: str) -> dict[str, int]:
        async with lock_of(sid):
            return {"rows": await asyncio.to_thread(st.undo, sid, True)}

    @app.post("/api/sessions/{sid}/continue")
    async def continue_(sid: str, body: Continue | None = None) -> dict[str, Any]:
        body = body or Continue()  # no body: every default
        async with lock_of(sid):
            await _room(sid, body.max_rows, "max_rows")
            d = await asyncio.to_thread(st.drawing, sid)
            if body.seed is None:  # every turn is seeded: a fresh seed, stored with the rows
                body = body.model_copy(update={"seed": secrets.randbelow(2**31)})
            new, drawn, w = await asyncio.to_thread(_continue, app.state.models, d.strokes,
                                                    body)
            model = body.model if drawn is None else f"{body.model}:{drawn}"
            guided = f" w={w:g}" if w else ""
            source = f"{model}@{body.temperature:g}{guided} seed={body.seed}"
            n = d.session.rows
            if len(new):
                n = await asyncio.to_thread(st.append, sid, new, "vinci", source)
        return {"strokes": new.tolist(), "rows": n, "source": source, "seed": body.seed,
                "class": drawn, "guidance": w}

    @app.get("/api/sessions/{sid}/export.{fmt}")
    async def export(sid: str, fmt: str, paper: str = "A4", pen: str = "z") -> Response:
        d = await asyncio.to_thread(st.drawing, sid)
        name = f"vinci-{sid}.{fmt}"
        head = {"Content-Disposition": f'attachment; filename="{name}"'}
        if fmt == "json":
            return JSONResponse(export_record(d), headers=head)
        if not len(d.strokes):
            raise ApiError(409, "id", f"session {sid!r} has nothing drawn to export yet")
        if fmt in ("gcode", "hpgl"):
            try:
                style = make_plot_style(paper, None, pen)
            except InputError as exc:
                raise ApiError(422, "paper" if "paper" in str(exc) else "pen", str(exc)) from None
            text = (render_gcode(d.strokes, style, name) if fmt == "gcode"
                    else render_hpgl(d.strokes, style))
            return Response(text, media_type="text/plain", headers=head)
        if fmt == "svg":
            return Response(svg_by(d.strokes, d.by), media_type="image/svg+xml", headers=head)
        if fmt == "png":
            png = await asyncio.to_thread(png_by, d.strokes, d.by)
            return Response(png, media_type="image/png", headers=head)
        raise ApiError(404, "format", f"format {fmt!r}: use svg, png, json, gcode or hpgl")

    @app.get("/")
    async def page() -> Response:
        return FileResponse(str(STATIC / "index.html"), media_type="text/html")

    @app.get("/static/{name}")
    async def static(name: str) -> Response:
        kinds = {".js": "text/javascript", ".css": "text/css"}
        path = STATIC / name
        suffix = Path(name).suffix
        if "/" in name or suffix not in kinds or not path.is_file():
            raise ApiError(404, "path", f"no static file {name!r}")
        return FileResponse(str(path), media_type=kinds[suffix])

    return app


def startup_token() -> str:
    return secrets.token_urlsafe(24)


__all__ = ["LOOPBACK_HOSTS", "MAX_BODY", "Continue", "NewSession", "Strokes", "create_app",
           "startup_token"]
