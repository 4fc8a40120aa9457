// Vinci studio page: plain JS, no build step, works offline (everything served locally).
"use strict";

const token = new URLSearchParams(location.search).get("token");
const $ = (id) => document.getElementById(id);
const canvas = $("canvas");
const ctx = canvas.getContext("2d");
const COLORS = { person: "#111111", vinci: "#d62728", item: "#8a8a8a" };
const PAUSE_MS = 1500; // automatic turn-taking: Vinci answers after this pause

let sessionId = null;
let rows = [];   // stroke-3 rows of the drawing: [dx, dy, lift]
let by = [];     // who drew each row
let current = null; // the stroke being drawn: absolute points
let busy = false;
let pauseTimer = null;

function status(text) { $("status").textContent = text; }

async function api(method, path, body) {
  const headers = { "Content-Type": "application/json" };
  if (token) headers["X-Vinci-Token"] = token;
  const res = await fetch(path, { method, headers,
    body: body === undefined ? undefined : JSON.stringify(body) });
  const data = await res.json().catch(() => ({}));
  if (!res.ok) throw new Error(data.error || `${res.status} ${res.statusText}`);
  return data;
}

function endPoint() { // absolute position after all rows
  let x = 0, y = 0;
  for (const r of rows) { x += r[0]; y += r[1]; }
  return [x, y];
}

function redraw(upto) {
  const n = upto === undefined ? rows.length : upto;
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  ctx.lineWidth = 3; ctx.lineCap = "round"; ctx.lineJoin = "round";
  let x = 0, y = 0, down = false;
  for (let i = 0; i < n; i++) {
    const nx = x + rows[i][0], ny = y + rows[i][1];
    if (down) {
      ctx.strokeStyle = COLORS[by[i]] || "#111";
      ctx.beginPath(); ctx.moveTo(x, y); ctx.lineTo(nx, ny); ctx.stroke();
    }
    x = nx; y = ny; down = rows[i][2] < 0.5;
  }
  if (current && current.length > 1) {
    ctx.strokeStyle = COLORS.person;
    ctx.beginPath(); ctx.moveTo(current[0][0], current[0][1]);
    for (const p of current.slice(1)) ctx.lineTo(p[0], p[1]);
    ctx.stroke();
  }
}

function toCanvas(ev) {
  const box = canvas.getBoundingClientRect();
  return [(ev.clientX - box.left) * canvas.width / box.width,
          (ev.clientY - box.top) * canvas.height / box.height];
}

async function ensureSession() {
  if (sessionId) return sessionId;
  const participant = $("participant").value.trim() || undefined;
  const data = await api("POST", "/api/sessions", { participant, mode: "free" });
  sessionId = data.id;
  history.replaceState(null, "", `${location.pathname}${location.search}#session=${sessionId}`);
  return sessionId;
}

canvas.addEventListener("pointerdown", (ev) => {
  if (busy) return;
  canvas.setPointerCapture(ev.pointerId);
  clearTimeout(pauseTimer);
  current = [toCanvas(ev)];
});
canvas.addEventListener("pointermove", (ev) => {
  if (!current) return;
  const events = ev.getCoalescedEvents ? ev.getCoalescedEvents() : [ev];
  for (const e of events.length ? events : [ev]) {
    const p = toCanvas(e), q = current[current.length - 1];
    if (Math.hypot(p[0] - q[0], p[1] - q[1]) >= 2) current.push(p);
  }
  redraw();
});
async function finishStroke() {
  if (!current) return;
  const pts = current; current = null;
  if (pts.length < 2) { redraw(); return; }
  let [x, y] = endPoint();
  const add = pts.map((p, i) => {
    const r = [p[0] - x, p[1] - y, i === pts.length - 1 ? 1 : 0];
    x = p[0]; y = p[1];
    return r;
  });
  rows.push(...add); by.push(...add.map(() => "person"));
  redraw();
  pending.push(add);
  await flush();
  if ($("auto").checked) pauseTimer = setTimeout(vinciTurn, PAUSE_MS);
}
// Strokes not yet acknowledged by the server, in order: kept and retried until saved.
const pending = [];
let flushing = null;
let retryTimer = null;
function flush() {
  if (!flushing) {
    flushing = (async () => {
      clearTimeout(retryTimer);
      try {
        await ensureSession();
        while (pending.length) {
          const data = await api("POST", `/api/sessions/${sessionId}/strokes`,
                                 { strokes: pending[0] });
          pending.shift();
          status(`saved · ${data.rows} rows`);
        }
        refreshGallery();
      } catch (err) {
        status(`not saved yet (${pending.length} stroke(s) kept, retrying): ${err.message}`);
        retryTimer = setTimeout(flush, 2000);
      } finally { flushing = null; }
    })();
  }
  return flushing;
}
canvas.addEventListener("pointerup", finishStroke);
canvas.addEventListener("pointercancel", finishStroke);

function animate(start) {
  return new Promise((resolve) => {
    let i = start;
    const step = () => {
      i += 1; redraw(i);
      if (i < rows.length) setTimeout(step, 25); else resolve();
    };
    step();
  });
}

async function vinciTurn() {
  if (busy) return;
  await flush();
  if (pending.length) return; // the person's strokes come first
  busy = true; $("turn").disabled = true; status("Vinci is drawing…");
  try {
    await ensureSession();
    const body = { model: $("model").value.trim() || "default",
                   temperature: parseFloat($("temperature").value),
                   max_rows: parseInt($("max-rows").value, 10) || 30 };
    const cls = $("class").value.trim();
    if (cls) body.class = cls;
    const data = await api("POST", `/api/sessions/${sessionId}/continue`, body);
    const start = rows.length;
    rows.push(...data.strokes); by.push(...data.strokes.map(() => "vinci"));
    await animate(start);
    status(`Vinci drew ${data.strokes.length} rows (${data.source}) · ${data.rows} rows`);
    refreshGallery();
  } catch (err) { status(`Vinci could not draw: ${err.message}`); }
  busy = false; $("turn").disabled = false;
}

async function load(id) {
  if (pending.length) { status("still saving the last strokes; try again in a moment"); return; }
  const data = await api("GET", `/api/sessions/${id}`);
  sessionId = id; rows = data.strokes; by = data.by; current = null;
  history.replaceState(null, "", `${location.pathname}${location.search}#session=${id}`);
  const it = data.item && items.find((i) => i.name === data.item);
  $("item-text").textContent = data.mode === "torrance"
    ? `Torrance item ${data.item}: ${it ? it.description : ""}` : "";
  redraw(); status(`session ${id} · ${rows.length} rows`);
  refreshGallery();
}

async function refreshGallery() {
  try {
    const data = await api("GET", "/api/sessions");
    const ul = $("gallery"); ul.replaceChildren();
    for (const s of data.sessions) {
      const li = document.createElement("li");
      li.dataset.id = s.id;
      if (s.id === sessionId) li.className = "current";
      if (s.rows) {
        const img = document.createElement("img");
        img.alt = `session ${s.id}`;
        img.src = `/api/sessions/${s.id}/export.svg?rows=${s.rows}`;
        li.append(img);
      } else {
        const span = document.createElement("span"); span.className = "empty";
        span.textContent = "empty"; li.append(span);
      }
      li.append(`${s.participant} · ${s.rows} rows`);
      li.addEventListener("click", () => load(s.id));
      ul.append(li);
    }
  } catch (err) { status(`gallery: ${err.message}`); }
}

async function takeBack(path, what) {
  await flush();
  if (!sessionId || busy || pending.length) return;
  try {
    await api("POST", `/api/sessions/${sessionId}/${path}`);
    await load(sessionId);
    status(what);
  } catch (err) { status(`${what} failed: ${err.message}`); }
}

$("undo").addEventListener("click", () => takeBack("undo", "undone"));
$("clear").addEventListener("click", () => takeBack("clear", "cleared"));
$("new").addEventListener("click", () => {
  if (pending.length) { status("still saving the last strokes; try again in a moment"); return; }
  sessionId = null; rows = []; by = []; current = null; redraw();
  $("item-text").textContent = ""; $("item").value = "";
  history.replaceState(null, "", `${location.pathname}${location.search}`);
  status("new drawing"); refreshGallery();
});
$("turn").addEventListener("click", vinciTurn);
$("temperature").addEventListener("input", () => {
  $("temperature-value").textContent = $("temperature").value;
});
for (const a of document.querySelectorAll("#exports a")) {
  a.addEventListener("click", (ev) => {
    ev.preventDefault();
    if (!sessionId) { status("draw something first"); return; }
    const q = token ? `?token=${encodeURIComponent(token)}` : "";
    location.href = `/api/sessions/${sessionId}/export.${a.dataset.fmt}${q}`;
  });
}

let items = [];
async function loadItems() {
  try {
    items = (await api("GET", "/api/items")).items;
    for (const it of items) {
      const o = document.createElement("option");
      o.value = it.name; o.textContent = it.name; $("item").append(o);
    }
  } catch (err) { status(`items: ${err.message}`); }
}

async function startItem() {
  const name = $("item").value;
  if (!name) { status("pick a Torrance item first"); return; }
  const it = items.find((i) => i.name === name);
  const participant = $("participant").value.trim() || undefined;
  try {
    const data = await api("POST", "/api/sessions", { participant, mode: "torrance",
                                                      item: name });
    await load(data.id);
  } catch (err) { status(`could not start the item: ${err.message}`); }
}

$("start-item").addEventListener("click", startItem);
$("next-item").addEventListener("click", () => {
  const sel = $("item");
  sel.selectedIndex = Math.min(sel.selectedIndex + 1, sel.options.length - 1);
  startItem();
});
$("score").addEventListener("click", async () => {
  if (!sessionId) { status("start a Torrance item first"); return; }
  try {
    const s = await api("GET", `/api/sessions/${sessionId}/score`);
    const closure = s.closure ? `, closure ${s.closure.score} (${s.closure.reason})` : "";
    status(`${s.item}: builds on the figure: ${s.builds_on_seed ? "yes" : "no"} ` +
           `(${s.new_ink} px of new ink)${closure}`);
  } catch (err) { status(`score: ${err.message}`); }
});
loadItems();

const fromHash = new URLSearchParams(location.hash.slice(1)).get("session");
if (fromHash) load(fromHash).catch((err) => status(err.message)); else refreshGallery();
redraw();
