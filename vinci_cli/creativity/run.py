"""Running the Torrance-style battery: drawing, scoring, the ``scores.json`` document and the
report folder (``scores.json``, ``responses/`` pictures, ``index.html``; a missing or empty
folder, marked ``torrance-report`` and locked while it is written, :mod:`vinci_cli.folders`).

The per-response measures are :mod:`vinci_cli.creativity.measures`; the population half
(originality shares, norms, composites) is :func:`population_scores`. The composite is a
mean of z-scores against *this run's* responses to each item (all its subjects together),
so it ranks the subjects of one run; with one subject it is 0 by construction.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

import vinci_cli  # the package itself, for __version__
from vinci_cli import fileio, folders, limits
from vinci_cli.creativity import report as report_mod
from vinci_cli.creativity.bank import (
    BATCH_SIZE,
    ClassBank,
    mixture_conditional_nll,
    step_nlls_many,
)
from vinci_cli.creativity.items import FORMS, Item
from vinci_cli.creativity.judge import BankJudge, Judge
from vinci_cli.creativity.measures import (
    Closure,
    Elaboration,
    Norms,
    ScoringConfig,
    Validity,
    added_pen_strokes,
    builds_on_seed,
    class_shares,
    composite,
    elaboration,
    fill_surprise,
    flexibility,
    norms,
    originality_points,
    premature_closure,
    response_measures,
    semantic_diversity,
    single_straight_line,
    stroke_ends,
)
from vinci_cli.creativity.subjects import Responder, Subject, unique_names
from vinci_cli.errors import InputError
from vinci_cli.model.classes import all_classes, has_classes
from vinci_cli.seeding import derive_seed
from vinci_cli.sketch.formats import SketchRecord
from vinci_cli.sketch.render import write_sketches
from vinci_cli.sketch.strokes import as_stroke3


class Scored(NamedTuple):
    """Everything the scoring says about one response."""

    subject: str
    item: str
    index: int
    strokes: NDArray[np.float32]
    n_seed: int
    label: str
    margin: float
    probs: NDArray[np.float64]
    recognised: bool
    validity: Validity
    valid: bool
    first_row: int | None
    elaboration: Elaboration
    closure: Closure | None
    surprise: float | None


def score_responses(
    responses: Mapping[tuple[str, str], Sequence[ArrayLike]],
    items: Mapping[str, Item],
    judge: Judge | ClassBank,
    reference: torch.nn.Module | None,
    config: ScoringConfig,
    on_batch: Callable[[], None] | None = None,
) -> list[Scored]:
    """Classify and score every response (no population statistics yet).

    ``responses[(subject, item)]`` are stroke-3 drawings whose first rows are the item's
    seed; ``judge`` a :mod:`vinci_cli.creativity.judge` judge (a bare ClassBank is taken as
    its :class:`BankJudge`); ``reference`` a model for the surprise term (None: no
    surprise). ``on_batch()`` is called after each batch of
    :data:`~vinci_cli.creativity.bank.BATCH_SIZE` sketches of each pass (judge, reference).
    """
    keys = [(s, i, k) for (s, i), rs in responses.items() for k in range(len(rs))]
    sketches = [as_stroke3(responses[(s, i)][k]) for s, i, k in keys]
    if not sketches:
        return []
    if isinstance(judge, ClassBank):
        judge = BankJudge(judge)
    prefix_ends = [stroke_ends(s3, len(items[i].seed)) for s3, (_, i, _) in
                   zip(sketches, keys, strict=True)]
    verdicts = judge.verdicts(sketches, prefix_ends, on_batch=on_batch)
    # A class-conditional reference is the uniform mixture of its classes (one bound
    # model per class); any other reference is one model.
    refs = [] if reference is None else (
        all_classes(reference) if has_classes(reference) else [reference])
    ref_steps = step_nlls_many(refs, sketches, on_batch=on_batch) if refs else None
    out = []
    for j, (s, i, k) in enumerate(keys):
        item = items[i]
        s3 = sketches[j]
        n_seed = len(item.seed)
        final, prefixes = verdicts[j]
        geo = builds_on_seed(s3, n_seed, config)
        valid = bool(geo.ok and final.recognised)
        first = None
        if valid:
            for k_rows, v in zip(prefix_ends[j], prefixes, strict=True):
                if v.recognised and v.label == final.label:
                    first = k_rows
                    break
        elab = elaboration(s3, first)
        closure = (
            premature_closure(s3, n_seed, item.gap, config) if item.gap is not None else None
        )
        surprise = (
            mixture_conditional_nll([m[j] for m in ref_steps], n_seed)
            if ref_steps is not None and valid else None
        )
        out.append(
            Scored(
                s, i, k, s3, n_seed, final.label, final.margin, final.probs, final.recognised,
                geo, valid, first, elab, closure, surprise,
            )
        )
    return out


def population_scores(
    scored: Sequence[Scored],
    subjects: Sequence[str],
    items: Sequence[Item],
    class_names: Sequence[str],
    config: ScoringConfig,
) -> dict:
    """Originality, flexibility, norms and composites: the population half of the scoring.

    Returns ``{"responses": [...], "subjects": {...}, "norms": {...}}`` with plain JSON
    values (the ``scores.json`` layout of docs/torrance.md, without the run's metadata).
    """
    # The gaming checks (docs/torrance.md): pure functions of the strokes, every response.
    gaming = {
        (r.subject, r.item, r.index): (
            added_pen_strokes(r.strokes, r.n_seed),
            single_straight_line(r.strokes, r.n_seed, config.line_tolerance),
        )
        for r in scored
    }
    by_item: dict[str, list[Scored]] = {it.name: [] for it in items}
    for r in scored:
        by_item[r.item].append(r)
    resp_rows: list[dict] = []
    norms_out: dict[str, dict] = {}
    per_subject_item: dict[tuple[str, str], list[dict]] = {}
    run_shares = class_shares([r.label for r in scored if r.valid])
    for it in items:
        rs = by_item[it.name]
        shares = (
            run_shares if config.originality_pool == "run"
            else class_shares([r.label for r in rs if r.valid])
        )
        used: dict[str, set[str]] = {}
        rows = []
        for r in sorted(rs, key=lambda r: (r.subject, r.index)):
            seen = used.setdefault(r.subject, set())
            new_class = r.valid and r.label not in seen
            if r.valid:
                seen.add(r.label)
            orig = originality_points(shares.get(r.label, 0.0), config) if r.valid else 0
            m = response_measures(
                r.valid, new_class, orig, r.surprise, r.elaboration.strokes,
                r.closure.score if r.closure is not None else None,
            )
            rows.append((r, m, orig, shares.get(r.label, 0.0) if r.valid else None))
        filled = fill_surprise([m for _, m, _, _ in rows])
        ref = norms(filled)
        norms_out[it.name] = {"mean": ref.mean, "std": ref.std, "n": len(rs)}
        for (r, _m, orig, share), f in zip(rows, filled, strict=True):
            per_subject_item.setdefault((r.subject, it.name), []).append(f)
            z = composite([f], ref)
            resp_rows.append(_response_json(r, orig, share, class_names, z,
                                            gaming[(r.subject, r.item, r.index)]))
    subj_out: dict[str, dict] = {}
    for s in subjects:
        mine = [r for r in scored if r.subject == s]
        valid = [r for r in mine if r.valid]
        item_scores = {}
        comps = []
        for it in items:
            rows_si = per_subject_item.get((s, it.name), [])
            if not rows_si:
                continue
            ref = Norms(norms_out[it.name]["mean"], norms_out[it.name]["std"])
            c = composite(rows_si, ref)
            if c is not None:
                comps.append(c)
            v_si = [r for r in valid if r.item == it.name]
            item_scores[it.name] = {
                "responses": len(rows_si),
                "fluency": len(v_si),
                "flexibility": flexibility([r.label for r in v_si]),
                "sds": semantic_diversity(np.array([r.probs for r in v_si]))
                if v_si else 0.0,
                "originality": float(sum(x["originality"] for x in rows_si)),
                "composite": c,
            }
        surprises = [r.surprise for r in valid if r.surprise is not None]
        closures = [r.closure.score for r in mine if r.closure is not None and r.valid]
        hacks = [gaming[(r.subject, r.item, r.index)] for r in mine]
        inked = [g for r, g in zip(mine, hacks, strict=True) if r.validity.new_ink > 0]
        subj_out[s] = {
            "responses": len(mine),
            "fluency": len(valid),
            "validity": len(valid) / len(mine) if mine else 0.0,
            "flexibility": flexibility([r.label for r in valid]),
            "flexibility_per_item": float(
                np.mean([v["flexibility"] for v in item_scores.values()])
            ) if item_scores else 0.0,
            "sds": semantic_diversity(np.array([r.probs for r in valid])) if valid else 0.0,
            "originality": float(sum(v["originality"] for v in item_scores.values())),
            "originality_per_valid": float(
                sum(v["originality"] for v in item_scores.values()) / len(valid)
            ) if valid else 0.0,
            "surprise": float(np.mean(surprises)) if surprises else None,
            "elaboration_strokes": float(np.mean([r.elaboration.strokes for r in valid]))
            if valid else 0.0,
            "elaboration_ink": float(np.mean([r.elaboration.ink for r in valid]))
            if valid else 0.0,
            "closure": float(np.mean(closures)) if closures else None,
            # Over every response, valid or not: gaming is not limited to valid responses.
            "added_strokes": float(np.mean([n for n, _ in hacks])) if hacks else None,
            # Over the responses that added ink (no ink is a different failure: invalid).
            "straight_line_share": float(np.mean([line for _, line in inked]))
            if inked else None,
            "composite": float(np.mean(comps)) if comps else None,
            "classes": dict(Counter(r.label for r in valid).most_common()),
            "items": item_scores,
        }
    return {"responses": resp_rows, "subjects": subj_out, "norms": norms_out}


def _response_json(
    r: Scored, orig: int, share: float | None, class_names: Sequence[str], z: float | None,
    gaming: tuple[int, bool],
) -> dict:
    top = np.argsort(-r.probs)[:3]
    return {
        "id": f"{_slug(r.subject)}--{r.item}--{r.index}",
        "subject": r.subject,
        "item": r.item,
        "index": r.index,
        "n_seed": r.n_seed,
        "strokes": np.round(r.strokes, 3).tolist(),
        "label": r.label,
        "margin": round(float(r.margin), 6),
        "top_classes": [[class_names[int(t)], round(float(r.probs[t]), 6)] for t in top],
        "recognised": bool(r.recognised),
        "new_ink": round(float(r.validity.new_ink), 3),
        "enough_ink": bool(r.validity.enough_ink),
        "touches_seed": bool(r.validity.touches),
        "valid": bool(r.valid),
        "class_share": None if share is None else round(float(share), 6),
        "originality": int(orig),
        "surprise": None if r.surprise is None else round(float(r.surprise), 6),
        "first_recognised_row": r.first_row,
        "elaboration_strokes": int(r.elaboration.strokes),
        "elaboration_ink": round(float(r.elaboration.ink), 3),
        "closure": None if r.closure is None else int(r.closure.score),
        "closure_reason": None if r.closure is None else r.closure.reason,
        "added_strokes": int(gaming[0]),
        "straight_line": bool(gaming[1]),
        "composite": None if z is None else round(float(z), 6),
    }


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "subject"


def config_dict(config: ScoringConfig) -> dict:
    return asdict(config)


# ----------------------------------------------------------------------------- a whole run


@dataclass(frozen=True)
class BatteryConfig:
    """How a battery run is given (the CLI maps its options onto these)."""

    responses: int = 4
    """Responses per subject and item."""
    seed: int = 0
    """Seed of every random draw of the run."""
    form: str = "B"
    """A (parallel lines) or B (circles) for the repeated-figures activity."""
    max_len: int | None = None
    """Most new rows per response (None: each model's own ``max_seq_len``)."""
    png: bool = True
    """Also write a PNG of each response (SVGs are always written)."""

    def __post_init__(self) -> None:
        if self.responses < 1:
            raise InputError(f"--responses must be at least 1, got {self.responses}")
        limits.check("responses", self.responses, f"--responses {self.responses}")
        if self.form.upper() not in FORMS:
            raise InputError(f"--form {self.form!r}: use A (parallel lines) or B (circles)")
        if self.max_len is not None and self.max_len < 1:
            raise InputError(f"--max-len must be at least 1, got {self.max_len}")


def battery_steps(subjects: int, items: int, responses: int, reference: bool) -> int:
    """How many times :func:`run_battery` calls ``on_step`` when no part fails: a load per
    subject, a draw per subject and item, a scoring batch per :data:`BATCH_SIZE` responses
    (twice with a reference model), the population scores, the pictures of each item, and
    the report."""
    batches = math.ceil(subjects * items * responses / BATCH_SIZE)
    return subjects + subjects * items + batches * (2 if reference else 1) + 1 + items + 1


def run_battery(
    subjects: Sequence[Subject | Responder],
    items: Sequence[Item],
    judge: Judge | ClassBank,
    reference: tuple[str, torch.nn.Module] | None,
    out_dir: str,
    run: BatteryConfig | None = None,
    scoring: ScoringConfig | None = None,
    on_step: Callable[[str], None] | None = None,
) -> dict:
    """Run the battery, score it and write ``out_dir`` (scores.json, pictures, index.html).

    Every subject is loaded first (an unknown model or run directory raises before any
    work; pass ready :class:`Responder` objects to load them earlier). A subject or item
    that fails while drawing is recorded in ``failures`` and the rest goes on; the report
    covers what finished. ``on_step(description)`` is called after each unit of work (for
    a progress bar: :func:`battery_steps` of them when nothing fails). Returns the
    ``scores.json`` document.
    """
    run = run or BatteryConfig()
    scoring = scoring or ScoringConfig()
    if isinstance(judge, ClassBank):
        judge = BankJudge(judge)
    out = Path(out_dir)
    folders.check(out, folders.REPORT, option="--output")  # a missing or empty folder only
    tick = on_step if callable(on_step) else (lambda _d: None)
    responders = []
    for s in subjects:
        responders.append(s if isinstance(s, Responder) else Responder(s, run.max_len))
        tick(f"loaded {responders[-1].subject.name}")
    subjects = unique_names([r.subject for r in responders])
    failures: list[dict] = []
    responses: dict[tuple[str, str], list[NDArray[np.float32]]] = {}
    for si, (s, resp) in enumerate(zip(subjects, responders, strict=True)):
        for ii, item in enumerate(items):
            try:
                drawn = resp.respond(item, run.responses, derive_seed(run.seed, si, ii))
                for d in drawn:
                    check = as_stroke3(d)
                    if len(check) < len(item.seed) or not np.array_equal(
                        check[: len(item.seed)], item.seed
                    ):
                        raise ValueError("the response does not start with the item's seed")
                responses[(s.name, item.name)] = drawn
            except KeyboardInterrupt:
                raise
            except Exception as exc:  # a failed part is reported, the rest goes on
                failures.append(
                    {"subject": s.name, "item": item.name, "error": _one_line(exc)}
                )
            tick(f"{s.name}: {item.name}")
    items_by_name = {i.name: i for i in items}
    scored = score_responses(
        responses, items_by_name, judge, None if reference is None else reference[1], scoring,
        on_batch=lambda: tick("scoring"),
    )
    tick("scored")
    pop = population_scores(
        scored, [s.name for s in subjects], items, judge.names, scoring
    )
    doc = {
        "format": "vinci-torrance",
        "format_version": 1,
        "vinci_version": vinci_cli.__version__,
        "form": run.form.upper(),
        "seed": run.seed,
        "responses_per_item": run.responses,
        "judge": judge.describe(),
        **({"bank": {k: v for k, v in judge.describe().items() if k != "judge"}}
           if isinstance(judge, BankJudge) else {}),
        "reference_model": None if reference is None else reference[0],
        "scoring": config_dict(scoring),
        "items": [
            {
                "name": i.name,
                "activity": i.activity,
                "shape": i.shape,
                "description": i.description,
                "seed": np.round(i.seed, 3).tolist(),
                "gap": None if i.gap is None else [list(i.gap[0]), list(i.gap[1])],
            }
            for i in items
        ],
        "subjects": [
            {"name": s.name, "kind": s.kind, "spec": s.spec, "temperature": s.temperature,
             **({"guidance": "own" if getattr(r, "own_guidance", False) else s.guidance}
                if s.kind == "model" else {}),
             **pop["subjects"][s.name]}
            for s, r in zip(subjects, responders, strict=True)
        ],
        "norms": pop["norms"],
        "responses": pop["responses"],
        "failures": failures,
    }
    with folders.writing(out, folders.REPORT, option="--output"):
        _write_report(out, doc, items, run, tick)
    return doc


def _write_report(out: Path, doc: dict, items: Sequence[Item], run: BatteryConfig,
                  tick: Callable[[str], None]) -> None:
    pictures = out / "responses"
    for item in items:
        for row in (r for r in doc["responses"] if r["item"] == item.name):
            rec = SketchRecord(np.asarray(row["strokes"], dtype=np.float32), row["n_seed"])
            row["svg"] = f"responses/{row['id']}.svg"
            write_sketches(pictures / f"{row['id']}.svg", rec)
            if run.png:
                row["png"] = f"responses/{row['id']}.png"
                write_sketches(pictures / f"{row['id']}.png", rec, size=192)
        tick(f"pictures: {item.name}")
    fileio.write_json(out / "scores.json", doc)
    fileio.write_text(out / "index.html", report_mod.render_html(doc, out))
    tick("report written")


def _one_line(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {' '.join(str(exc).split())}"
