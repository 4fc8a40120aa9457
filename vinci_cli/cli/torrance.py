"""`vinci torrance`: the TTCT-Figural-style battery, machine-scored, with an HTML report."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from vinci_cli.cli.common import console, err_console, is_tty, step_progress
from vinci_cli.creativity.items import FORMS, battery, select_items
from vinci_cli.creativity.measures import ScoringConfig, composite_reference

# What --help shows for options whose default lives in a torch-backed module (bank, run,
# subjects): importing those here would put torch on every `vinci` start. The defaults are
# the engine's (None keeps them); tests/test_torrance.py checks these strings against it.
SHOWN_DEFAULTS = {"responses": "4", "seed": "0", "form": "B", "temperature": "0.5",
                  "beta": "4.0", "min_margin": "0.2"}
ITEM_NAMES = ", ".join(dict.fromkeys(i.name for f in FORMS for i in battery(f)))


def _list_items(form: str | None) -> None:
    from rich.table import Table

    forms = [form.upper()] if form else list(FORMS)
    table = Table(title="Torrance-style battery items", show_lines=False)
    for col in ("item", "activity", "forms"):
        table.add_column(col, no_wrap=True)
    table.add_column("what to do")
    rows: dict = {}
    for f in forms:
        for item in battery(f):
            rows.setdefault(item.name, (item, []))[1].append(f)
    for name, (item, fs) in rows.items():
        table.add_row(name, item.activity, "/".join(fs), item.description)
    console.print(table)


def _guidance(text: str) -> float | None:
    """``--guidance``: ``own`` → ``None`` (each class's own weight), else a number >= 0."""
    from vinci_cli.errors import InputError

    if text.strip().lower() == "own":
        return None
    try:
        w = float(text)
    except ValueError:
        w = math.nan
    if not (math.isfinite(w) and w >= 0):
        raise InputError(f"--guidance must be a number >= 0 or 'own', got {text!r}")
    return w


def register(app: typer.Typer) -> None:
    @app.command("torrance")
    def torrance_cmd(
        output: Annotated[
            Path | None,
            typer.Option("--output", "-o", help="Report directory (index.html, scores.json, "
                         "responses/). Required unless --list.", show_default=False),
        ] = None,
        model: Annotated[
            list[str] | None,
            typer.Option("--model", "-m", help="A subject: model name or path, optionally "
                         "NAME@T for its own temperature (repeatable; at least one --model "
                         "or --agent is required)."),
        ] = None,
        agent: Annotated[
            list[Path] | None,
            typer.Option("--agent", help="A subject: a trained agent's run directory "
                         "(repeatable)."),
        ] = None,
        trust_run: Annotated[
            bool, typer.Option("--trust-run", help="Let the --agent runs' config.json name "
                               "their reward by module:attr or file.py:attr (code; only for "
                               "runs from a source you trust, docs/security.md).")
        ] = False,
        responses: Annotated[
            int | None,
            typer.Option("--responses", "-n", help="Responses per subject and item.",
                         show_default=SHOWN_DEFAULTS["responses"]),
        ] = None,
        seed: Annotated[
            int | None, typer.Option("--seed", min=0, help="Seed of the whole run.",
                                     show_default=SHOWN_DEFAULTS["seed"])
        ] = None,
        form: Annotated[
            str | None, typer.Option("--form", help="A (parallel lines) or B (circles).",
                                     show_default=SHOWN_DEFAULTS["form"])
        ] = None,
        judge: Annotated[
            str | None,
            typer.Option("--judge", metavar="recogniser|bank",
                         help="Who says what a response is: the recogniser "
                         "(--recogniser, default the embedded one) or the likelihood bank "
                         "(--bank). docs/torrance.md says why the recogniser is the default.",
                         show_default="bank when --bank is given, else recogniser"),
        ] = None,
        recogniser: Annotated[
            Path | None,
            typer.Option("--recogniser", metavar="DIR",
                         help="A recogniser folder (`vinci recogniser train`) for --judge "
                         "recogniser.", show_default="the embedded recogniser"),
        ] = None,
        bank: Annotated[
            str | None,
            typer.Option("--bank", help="Class models: a folder of .gen.json files / model "
                         "dirs, or NAME,NAME,….", show_default="every model in the store"),
        ] = None,
        reference: Annotated[
            str | None,
            typer.Option("--reference", help="Generic model for the surprise term ('none' "
                         "to skip).", show_default="the embedded default model"),
        ] = None,
        temperature: Annotated[
            float | None,
            typer.Option("--temperature", "-t", help="Sampling temperature of model subjects "
                         "without @T.", show_default=SHOWN_DEFAULTS["temperature"]),
        ] = None,
        guidance: Annotated[
            str | None,
            typer.Option("--guidance", metavar="W|own", help="Class guidance of the model "
                         "subjects with classes: a weight >= 0, or 'own' for each class's "
                         "own weight, as vinci draw draws.", show_default="0 (plain)"),
        ] = None,
        item: Annotated[
            list[str] | None,
            typer.Option("--item", help=f"Run only these items (repeatable; see --list): "
                         f"{ITEM_NAMES}.", show_default="every item of the form"),
        ] = None,
        beta: Annotated[
            float | None, typer.Option("--beta", help="Class softmax inverse temperature β.",
                                       show_default=SHOWN_DEFAULTS["beta"])
        ] = None,
        min_margin: Annotated[
            float | None,
            typer.Option("--min-margin", help="Class probability margin to count as "
                         "recognised.", show_default=SHOWN_DEFAULTS["min_margin"]),
        ] = None,
        max_nll: Annotated[
            float | None,
            typer.Option("--max-nll", help="Also require the best class NLL/step to be at "
                         "most this to count as recognised.", show_default="off"),
        ] = None,
        frequent: Annotated[
            float | None,
            typer.Option("--frequent", help="Originality: class share scoring 0 points.",
                         show_default=str(ScoringConfig.frequent)),
        ] = None,
        rare: Annotated[
            float | None,
            typer.Option("--rare", help="Originality: class share below which 2 points.",
                         show_default=str(ScoringConfig.rare)),
        ] = None,
        originality_pool: Annotated[
            str | None,
            typer.Option("--originality-pool", help="Count class shares per 'item' (TTCT) or "
                         "over the whole 'run'.",
                         show_default=ScoringConfig.originality_pool),
        ] = None,
        max_len: Annotated[
            int | None, typer.Option("--max-len", help="Most new rows per response.",
                                     show_default="each model's max_seq_len")
        ] = None,
        no_png: Annotated[
            bool, typer.Option("--no-png", help="Write SVGs of the responses only.")
        ] = False,
        list_: Annotated[
            bool, typer.Option("--list", help="List the battery's items and exit.")
        ] = False,
        people: Annotated[
            Path | None,
            typer.Option("--people", metavar="DB_OR_FILE", help="Add the people who took the "
                         "battery in `vinci studio`: its database or `vinci studio export` "
                         ".ndjson (one subject per participant)."),
        ] = None,
    ) -> None:
        """Run the Torrance-style battery on models and agents and write a scored report.

        Composites are z-scores against the run's own subjects: compare subjects within a run.
        """
        # Function-local: these pull in torch (seconds), which `vinci --help` never needs.
        from vinci_cli import folders
        from vinci_cli.creativity import bank as classify
        from vinci_cli.creativity import run as battery_run
        from vinci_cli.creativity import subjects as subj
        from vinci_cli.creativity.judge import BankJudge, RecogniserJudge
        from vinci_cli.creativity.recogniser import load_recogniser
        from vinci_cli.errors import InputError, VinciError
        from vinci_cli.model import store

        judge_kind = judge or ("bank" if bank is not None else "recogniser")
        if judge_kind not in ("recogniser", "bank"):
            raise InputError(f"--judge {judge!r}: use 'recogniser' or 'bank'")
        if judge_kind == "recogniser" and bank is not None:
            raise InputError("--bank goes with --judge bank")
        if judge_kind == "bank" and recogniser is not None:
            raise InputError("--recogniser goes with --judge recogniser")
        if list_:
            if form is not None and form.upper() not in FORMS:
                raise InputError(f"--form {form!r}: use A (parallel lines) or B (circles)")
            _list_items(form)
            return
        if output is None:
            raise InputError("--output/-o REPORT_DIR is required (or use --list)")
        if output.exists() and not output.is_dir():
            raise InputError(f"--output {output}: exists and is not a directory")
        folders.check(output, folders.REPORT, option="--output")  # before any model loads
        if not model and not agent and people is None:
            raise InputError("give at least one subject: --model NAME, --agent RUN_DIR or "
                             "--people DB")
        persons = []
        if people is not None:
            from vinci_cli.studio.people import people_responders

            persons = people_responders(people)
        if trust_run and not agent:
            raise InputError("--trust-run goes with --agent RUN_DIR")
        run = _dataclass(battery_run.BatteryConfig, responses=responses, seed=seed, form=form,
                         max_len=max_len, png=False if no_png else None)
        scoring = _dataclass(ScoringConfig, frequent=frequent, rare=rare,
                             originality_pool=originality_pool)
        bank_cfg = _dataclass(classify.BankConfig, beta=beta, min_margin=min_margin,
                              max_nll=max_nll)
        items = select_items(item, run.form)
        t_default = {} if temperature is None else {"temperature": temperature}
        subjects = [subj.parse_model_subject(m, **t_default) for m in model or []]
        if guidance is not None:
            w = _guidance(guidance)
            subjects = [s._replace(name=f"{s.name} w={guidance.strip()}", guidance=w)
                        for s in subjects]
        for a in agent or []:
            if not a.is_dir():
                raise InputError(f"--agent {a}: no such run directory")
            subjects.append(subj.agent_subject(str(a)))
        ref_spec = "default" if reference is None else reference
        use_ref = ref_spec.lower() != "none"
        if use_ref and ref_spec == "default" and not store.default_available():
            err_console.print(
                "note: no embedded default model in this install; surprise is not scored "
                "(pass --reference MODEL)", markup=False)
            use_ref = False
        # The bar covers the loads too (models, the class bank): they take a while.
        total = 1 + battery_run.battery_steps(len(subjects) + len(persons), len(items),
                                              run.responses, use_ref)
        started = time.perf_counter()
        with step_progress("[bold]torrance[/]", "{task.description}") as progress:
            task = progress.add_task("loading subjects", total=total)

            def step(desc: str) -> None:
                progress.update(task, advance=1, description=desc)

            responders = [subj.Responder(s, run.max_len, trust=trust_run) for s in subjects]
            responders += persons
            if judge_kind == "bank":
                progress.update(task, description="loading the class bank")
                the_judge: Any = BankJudge(
                    classify.ClassBank.load(bank or classify.default_bank_spec(), bank_cfg))
            else:
                progress.update(task, description="loading the recogniser")
                the_judge = RecogniserJudge(load_recogniser(recogniser))
            step(f"loaded the {judge_kind}")
            ref = (ref_spec, store.load_model(ref_spec)) if use_ref else None
            doc = battery_run.run_battery(responders, items, the_judge, ref, str(output), run,
                                          scoring, on_step=step)
            progress.update(task, completed=total, description="done")
        if not is_tty() and not doc["failures"]:  # with failures, the error line says it
            err_console.print(
                f"torrance: {len(responders)} subject(s) × {len(items)} item(s) × "
                f"{run.responses} response(s) drawn and scored in "
                f"{time.perf_counter() - started:.1f} s", markup=False)
        def num(v: float | None, fmt: str) -> str:
            return "–" if v is None else format(v, fmt)

        for s in doc["subjects"]:
            console.print(
                f"{s['name']}: fluency {s['fluency']}/{s['responses']}, flexibility "
                f"{s['flexibility']}, originality {s['originality']:.0f}, composite "
                f"{num(s['composite'], '+.3f')}; added strokes "
                f"{num(s['added_strokes'], '.2f')}, single straight lines "
                f"{num(s['straight_line_share'], '.0%')}", markup=False)
        console.print(composite_reference(len(doc["subjects"]), run.responses), markup=False)
        console.print(f"report: {output / 'index.html'}", markup=False)
        if doc["failures"]:
            f = doc["failures"][0]
            raise VinciError(
                f"{len(doc['failures'])} part(s) of the run failed (first: {f['subject']} on "
                f"{f['item']}: {f['error']}); the report in {output} covers what finished"
            )


def _dataclass(cls, **options):
    """Build ``cls`` from the options that were given (None keeps the dataclass default)."""
    return cls(**{k: v for k, v in options.items() if v is not None})
