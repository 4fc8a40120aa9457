"""The static HTML report of a Torrance run (``REPORT_DIR/index.html``).

One self-contained page: inline CSS, every response as inline SVG (the seed in its own
colour), no scripts, fonts or images from anywhere else, so it opens offline. It is built
from the ``scores.json`` document alone (:func:`vinci_cli.creativity.run.run_battery`).
"""

from __future__ import annotations

import html
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vinci_cli.creativity.measures import composite_reference
from vinci_cli.sketch.formats import SketchRecord
from vinci_cli.sketch.render import make_style, render_svg

SUMMARY_ROWS: tuple[tuple[str, str, str, bool | None], ...] = (
    # key, label, format, higher is better (None: not a score, never highlighted)
    ("responses", "Responses", "{:d}", None),
    ("fluency", "Fluency (valid responses)", "{:d}", True),
    ("validity", "Validity (share valid)", "{:.0%}", True),
    ("flexibility", "Flexibility (distinct classes, whole test)", "{:d}", True),
    ("flexibility_per_item", "Flexibility per item (mean)", "{:.2f}", True),
    ("sds", "Semantic diversity (SDS, nats)", "{:.3f}", True),
    ("originality", "Originality (points)", "{:.0f}", True),
    ("originality_per_valid", "Originality per valid response", "{:.2f}", True),
    ("surprise", "Surprise (NLL/step given the seed)", "{:.3f}", True),
    ("elaboration_strokes", "Elaboration (strokes after recognisable)", "{:.2f}", True),
    ("elaboration_ink", "Elaboration (ink px after recognisable)", "{:.0f}", True),
    ("closure", "Resistance to premature closure (0–2)", "{:.2f}", True),
    # The gaming checks: one straight line out of every figure fools the judge.
    ("added_strokes", "Added pen-down strokes per response (mean)", "{:.2f}", None),
    ("straight_line_share", "Single straight line (share of inked responses)", "{:.0%}",
     False),
    ("composite", "Composite (mean z against this run; see below)", "{:+.3f}", True),
)

CSS = """
body { font-family: system-ui, -apple-system, 'Segoe UI', sans-serif; margin: 1.5rem;
       color: #1b1b1b; background: #fafafa; }
h1 { margin-bottom: 0.2rem; } h2 { margin-top: 2rem; border-bottom: 1px solid #ccc; }
.meta, .note { color: #555; font-size: 0.9rem; }
table { border-collapse: collapse; margin: 0.8rem 0; background: #fff; }
th, td { border: 1px solid #d0d0d0; padding: 0.3rem 0.6rem; text-align: right; }
th:first-child, td:first-child { text-align: left; }
thead th { background: #eef1f5; }
td.best { font-weight: bold; background: #e7f5e7; }
.failures { border: 2px solid #c62828; background: #fdecea; padding: 0.6rem 1rem; }
.item { margin: 1rem 0 2rem 0; }
.subject-row { display: flex; flex-wrap: wrap; gap: 0.6rem; margin: 0.4rem 0 1rem 0; }
.subject-name { font-weight: bold; margin-top: 0.6rem; }
.card { width: 176px; background: #fff; border: 1px solid #ccc; border-radius: 6px;
        padding: 4px; font-size: 0.75rem; }
.card.invalid { border-color: #e0a0a0; background: #fff7f7; }
.card svg { width: 168px; height: 168px; display: block; }
.card .cls { font-weight: bold; font-size: 0.85rem; }
.badge { display: inline-block; padding: 0 0.35rem; border-radius: 3px; color: #fff;
         font-size: 0.7rem; }
.badge.ok { background: #2e7d32; } .badge.no { background: #c62828; }
.seedkey { color: #d62728; font-weight: bold; } .inkkey { color: #111; font-weight: bold; }
dl { display: grid; grid-template-columns: auto auto; margin: 0.2rem 0; gap: 0 0.4rem; }
dt { color: #555; } dd { margin: 0; text-align: right; }
"""


def _e(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _fmt(value: Any, fmt: str) -> str:
    if value is None:
        return "–"
    try:
        if fmt.endswith("d}"):
            return fmt.format(int(value))
        return fmt.format(float(value))
    except (TypeError, ValueError):
        return _e(value)


def _inline_svg(row: Mapping[str, Any]) -> str:
    rec = SketchRecord(np.asarray(row["strokes"], dtype=np.float32), int(row["n_seed"]))
    svg = render_svg(rec, make_style(size=168, border=6, line_width=2.0))
    label = _e(f"{row['subject']} — {row['item']} #{row['index']}: {row['label']}")
    return svg.replace(
        "<svg ", f'<svg class="response" data-id="{_e(row["id"])}" role="img" '
        f'aria-label="{label}" ', 1,
    )


def _summary_table(subjects: Sequence[Mapping[str, Any]]) -> str:
    head = "".join(f"<th>{_e(s['name'])}</th>" for s in subjects)
    body = []
    for key, label, fmt, higher in SUMMARY_ROWS:
        vals = [s.get(key) for s in subjects]
        nums = [float(v) for v in vals if isinstance(v, int | float)]
        best = (max(nums) if higher else min(nums)) if len(nums) > 1 and higher is not None \
            else None
        cells = []
        for v in vals:
            cls = ' class="best"' if best is not None and v is not None and float(v) == best \
                and len(set(nums)) > 1 else ""
            cells.append(f"<td{cls}>{_fmt(v, fmt)}</td>")
        body.append(f'<tr data-key="{key}"><th scope="row">{_e(label)}</th>{"".join(cells)}</tr>')
    return (
        '<table id="subject-table" class="scores"><thead><tr><th>Measure</th>'
        f"{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"
    )


def _item_table(doc: Mapping[str, Any]) -> str:
    subjects = doc["subjects"]
    head = "".join(f"<th>{_e(s['name'])}</th>" for s in subjects)
    rows = []
    for it in doc["items"]:
        cells = []
        for s in subjects:
            v = s.get("items", {}).get(it["name"])
            if v is None:
                cells.append("<td>–</td>")
            else:
                cells.append(
                    f"<td>{_fmt(v.get('composite'), '{:+.2f}')} "
                    f"<small>({v['fluency']}/{v['responses']} valid, "
                    f"{v['flexibility']} cls)</small></td>"
                )
        rows.append(f"<tr><th scope='row'>{_e(it['name'])}</th>{''.join(cells)}</tr>")
    return (
        '<table id="item-table"><thead><tr><th>Item (composite against this run, fluency, '
        "flexibility)</th>"
        f"{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>"
    )


def _card(row: Mapping[str, Any]) -> str:
    ok = row["valid"]
    badge = '<span class="badge ok">valid</span>' if ok else '<span class="badge no">invalid</span>'
    why = []
    if not row["enough_ink"]:
        why.append("too little new ink")
    if not row["touches_seed"]:
        why.append("does not touch the seed")
    if not row["recognised"]:
        why.append("not recognised")
    facts = [
        ("margin", f"{row['margin']:.2f}"),
        ("originality", str(row["originality"]) if ok else "–"),
        ("surprise", _fmt(row.get("surprise"), "{:.2f}")),
        ("elaboration", f"{row['elaboration_strokes']} st / {row['elaboration_ink']:.0f} px"
         if ok else "–"),
    ]
    if row.get("added_strokes") is not None:
        facts.append(("added", f"{row['added_strokes']} st"
                      + (", straight line" if row.get("straight_line") else "")))
    if row.get("closure") is not None:
        facts.append(("closure", f"{row['closure']} ({row['closure_reason']})"))
    facts.append(("composite", _fmt(row.get("composite"), "{:+.2f}")))
    links = f'<a href="{_e(row["svg"])}">svg</a>' if row.get("svg") else ""
    if row.get("png"):
        links += f' · <a href="{_e(row["png"])}">png</a>'
    dl = "".join(f"<dt>{_e(k)}</dt><dd>{_e(v)}</dd>" for k, v in facts)
    return (
        f'<div class="card{"" if ok else " invalid"}" id="{_e(row["id"])}">'
        f"{_inline_svg(row)}"
        f'<div><span class="cls">{_e(row["label"])}</span> {badge}</div>'
        + (f'<div class="why">{_e("; ".join(why))}</div>' if why else "")
        + f"<dl>{dl}</dl><div>{links}</div></div>"
    )


def render_html(doc: Mapping[str, Any], out_dir: str | Path | None = None) -> str:
    """The report page for a ``scores.json`` document (a complete HTML string)."""
    subjects = doc["subjects"]
    failures = doc.get("failures") or []
    judge = doc.get("judge") or {"judge": "bank", **doc["bank"]}
    if judge["judge"] == "bank":
        judged = (f'class bank of {len(judge["classes"])} classes (β = {_e(judge["beta"])}, '
                  f'margin ≥ {_e(judge["min_margin"])}'
                  + (f', best NLL ≤ {_e(judge["max_nll"])}' if judge.get("max_nll") is not None
                     else "") + ")")
    else:
        judged = (f'judged by the recogniser ({len(judge["classes"])} classes + none, '
                  f'p ≥ {_e(judge["threshold"])})')
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        "<title>Vinci Torrance report</title>",
        f"<style>{CSS}</style></head><body>",
        "<h1>Vinci — Torrance-style figural test</h1>",
        f'<p class="meta">Form {_e(doc["form"])} · seed {_e(doc["seed"])} · '
        f'{_e(doc["responses_per_item"])} responses per item · {len(doc["items"])} items · '
        f'{judged} · surprise under '
        f'{_e(doc.get("reference_model") or "no reference model (surprise not scored)")} · '
        f'vinci {_e(doc.get("vinci_version", "?"))}. Seed in '
        '<span class="seedkey">red</span>, the response in <span class="inkkey">black</span>. '
        'All numbers are in <a href="scores.json">scores.json</a>; the rules are in '
        "docs/torrance.md.</p>",
    ]
    if failures:
        lis = "".join(
            f"<li><b>{_e(f['subject'])}</b> on <b>{_e(f.get('item') or 'all items')}</b>: "
            f"{_e(f['error'])}</li>"
            for f in failures
        )
        parts.append(
            f'<div class="failures" id="failures"><b>{len(failures)} part(s) of this run '
            f"failed</b>; the report covers what finished.<ul>{lis}</ul></div>"
        )
    parts.append("<h2>Subjects side by side</h2>")
    parts.append(_summary_table(subjects) if subjects else "<p>No subjects.</p>")
    parts.append(
        '<p class="note" id="composite-note">'
        f"{_e(composite_reference(len(subjects), int(doc['responses_per_item'])))}</p>"
    )
    parts.append("<h2>Per item</h2>")
    parts.append(_item_table(doc))
    by_item: dict[str, dict[str, list]] = {}
    for row in doc["responses"]:
        by_item.setdefault(row["item"], {}).setdefault(row["subject"], []).append(row)
    for it in doc["items"]:
        parts.append(
            f'<section class="item" id="item-{_e(it["name"])}"><h2>{_e(it["name"])}</h2>'
            f"<p>{_e(it['description'])} <small>({_e(it['activity'])}, seed shape "
            f"<code>{_e(it['shape'])}</code>)</small></p>"
        )
        rows_by_subject = by_item.get(it["name"], {})
        for s in subjects:
            rows = sorted(rows_by_subject.get(s["name"], []), key=lambda r: r["index"])
            parts.append(f'<div class="subject-name">{_e(s["name"])}</div>')
            if not rows:
                parts.append("<p><i>no responses (see failures)</i></p>")
                continue
            parts.append(
                '<div class="subject-row">' + "".join(_card(r) for r in rows) + "</div>"
            )
        parts.append("</section>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
