"""`vinci draw`: continue a seed shape or a seed file, written by ``-o``'s suffix.

    check_output_path → read_seed → drawings (continue the seed) → write_sketches

The seed is continued by Sketch-RNN models (``--model``, repeatable: one response each, round
robin; default the embedded ``default`` model when this build has it) or rolled out by a
trained agent (``--agent RUN_DIR``). Without any model the seed is drawn alone, with a note.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from vinci_cli import limits
from vinci_cli.cli.common import console, err_console, is_tty, step_progress
from vinci_cli.errors import InputError, NotBuiltError
from vinci_cli.sketch.formats import SketchRecord, read_seed_file
from vinci_cli.sketch.plotter import PLOTTER_SUFFIXES, PlotStyle, make_plot_style
from vinci_cli.sketch.render import (
    RenderStyle,
    check_output_path,
    check_picture,
    make_style,
    write_sketches,
)
from vinci_cli.sketch.shapes import DEFAULT_SIZE, seed_shape, seed_shape_names


def read_seed(shape: str | None, seed_file: Path | None, size: float | None,
              points: int | None) -> SketchRecord:
    """The seed drawing from ``--seed-shape`` or ``--seed-file`` (at most one of them); a
    blank page (no rows) without either."""
    if shape is not None and seed_file is not None:
        raise InputError("give --seed-shape or --seed-file, not both")
    if shape is None and seed_file is None:
        if size is not None or points is not None:
            raise InputError("--size and --points shape a --seed-shape")
        return SketchRecord(np.zeros((0, 3), np.float32), 0, {"seed_shape": None})
    if shape is not None:
        # Bounded here to name the options; seed_shape would only name its arguments.
        if size is not None:
            limits.check("seed_size", size, f"--size {size:g}")
        if points is not None:
            limits.check("sketch_rows", points, f"--points {points}", what="points")
        kwargs: dict[str, Any] = {} if size is None else {"size": size}
        strokes = seed_shape(shape, points=points, **kwargs)
        return SketchRecord(strokes, len(strokes), {"seed_shape": shape})
    assert seed_file is not None
    if size is not None or points is not None:
        raise InputError("--size and --points shape a --seed-shape; a --seed-file keeps its own")
    rec = read_seed_file(seed_file)
    return SketchRecord(rec.strokes, rec.n_seed,
                        {**rec.meta, "seed_shape": None, "seed_file": str(seed_file)})


def _seed_alone(seed: SketchRecord, n: int) -> list[SketchRecord]:
    meta = {**seed.meta, "n_seed": seed.n_seed}
    return [SketchRecord(seed.strokes, seed.n_seed, meta) for _ in range(n)]


def drawings(seed: SketchRecord, n: int, models: Sequence[str] = (), agent: Path | None = None,
             temperature: float | None = None, seed_value: int | None = None,
             max_len: int | None = None, trust: bool = False,
             class_name: str | None = None,
             guidance: float | None = None) -> list[SketchRecord]:
    """``n`` continuations of ``seed`` (a blank page when it has no rows): by ``models``
    (round robin), an ``agent``, the embedded default model, or — without any model — the
    seed alone (a note says so on stderr). ``class_name`` picks one class of
    class-conditional models (``MODEL:CLASS``); without it they draw a random class on a
    blank page and the best-fitting class of a seed. ``guidance`` samples them with class
    guidance (``sampling.sample(guide=)``) against their mean-class model; ``None`` is the
    model's own weight for each class (``classes.class_guidance``), else
    :data:`~vinci_cli.model.classes.DEFAULT_GUIDANCE`, for a model with classes, 0 for
    one without (0 turns it off).

    A progress bar on a terminal's stderr; otherwise one summary line there when done."""
    # Function-local: these pull in torch (seconds), which `vinci --help` never needs.
    from vinci_cli.creativity import subjects as subj
    from vinci_cli.model import store
    from vinci_cli.seeding import make_rng

    if models and agent is not None:
        raise InputError("give --model or --agent, not both")
    if temperature is not None and not temperature > 0:
        raise InputError(f"--temperature must be > 0, got {temperature}")
    if max_len is not None and max_len < 1:
        raise InputError(f"--max-len must be at least 1, got {max_len}")
    if guidance is not None and not (math.isfinite(guidance) and guidance >= 0):
        raise InputError(f"--guidance must be a number >= 0, got {guidance}")
    if guidance and agent is not None:
        raise InputError("--guidance guides a drawing model, not an --agent")
    if agent is None and not models:
        if not store.default_available() and not len(seed.strokes):
            raise NotBuiltError("a blank page needs a drawing model and the embedded default "
                                "is not in this build: pass --model NAME|PATH (or a "
                                "--seed-shape/--seed-file to draw the seed alone)")
        if not store.default_available():
            err_console.print("note: no drawing model is available (the embedded default model "
                              "is not in this build); drew the seed alone (pass --model "
                              "NAME|PATH)", markup=False)
            return _seed_alone(seed, n)
        models = ["default"]
    if class_name is not None:
        if agent is not None:
            raise InputError("--class picks a class of a drawing model, not of an --agent")
        models = [f"{m}:{class_name}" for m in models]
    # Every random draw descends from --seed (fresh entropy without it).
    base = int(make_rng(seed_value).integers(0, 2**31 - 1))
    if agent is not None:
        if not agent.is_dir():
            raise InputError(f"--agent {agent}: no such run directory")
        subjects = [subj.agent_subject(str(agent))]
    else:
        t = {} if temperature is None else {"temperature": temperature}
        # guidance None: the subject's default (DEFAULT_GUIDANCE where the model has classes).
        subjects = [subj.parse_model_subject(m, **t)._replace(guidance=guidance)
                    for m in models]
    # Response i comes from subject i mod k; each draws its share in one batch.
    share = [list(range(j, n, len(subjects))) for j in range(len(subjects))]
    out: list[SketchRecord | None] = [None] * n
    started = time.perf_counter()
    with step_progress("[bold]draw[/]", "{task.description}") as progress:
        # One step per subject to load and one per subject to draw its share.
        task = progress.add_task("loading", total=2 * len(subjects))
        responders = []
        for s in subjects:
            progress.update(task, description=f"loading {s.name}")
            responders.append(subj.Responder(s, max_len, trust=trust))
            progress.advance(task)
        for j, (resp, idx) in enumerate(zip(responders, share, strict=True)):
            progress.update(task, description=f"drawing {len(idx)} with {resp.subject.name}")
            if idx:
                drawn = resp.draw(seed.strokes, len(idx), base + 7919 * j)
                sub = resp.subject
                meta: dict[str, Any] = {**seed.meta, "seed": seed_value}
                if sub.kind == "agent":
                    meta["agent"] = sub.spec
                else:
                    meta.update(model=subj.subject_label(sub.spec), model_spec=sub.spec,
                                temperature=sub.temperature)
                    if sub.candidates > 1:  # generate-and-test: kept from this many each
                        meta["best_of"] = sub.candidates
                for k, (i, d) in enumerate(zip(idx, drawn, strict=True)):
                    cls = resp.last_classes[k] if resp.last_classes else None
                    w = resp.last_guidance[k] if resp.last_guidance else 0.0
                    out[i] = SketchRecord(d, len(seed.strokes), {
                        **meta, **({"word": cls} if cls else {}),
                        **({"guidance": w} if w else {})})
            progress.advance(task)
        progress.update(task, description="done")
    if not is_tty():
        names = ", ".join(s.name for s in subjects)
        err_console.print(f"draw: {n} sketch(es) by {names} in "
                          f"{time.perf_counter() - started:.1f} s", markup=False)
    assert all(r is not None for r in out)
    return out  # type: ignore[return-value]


def write(output: Path, records: list[SketchRecord], **style: Any) -> Path:
    """Write the sketches by ``output``'s suffix and say so on stdout."""
    path = write_sketches(output, records, **style)
    what = "sketch" if len(records) == 1 else f"{len(records)} sketches"
    console.print(f"wrote {what} to {path}", markup=False)
    return path


def register(app: typer.Typer) -> None:
    @app.command("draw")
    def draw(
        output: Annotated[
            Path,
            typer.Option("--output", "-o",
                         help="Output file; its suffix picks the format: .svg, .png, .gif, .json, "
                         "or .gcode/.hpgl for a pen plotter (docs/studio.md).",
                         show_default=False),
        ],
        seed_shape_name: Annotated[
            str | None,
            typer.Option("--seed-shape", metavar="NAME",
                         help="Start from a built-in seed shape: "
                         f"{', '.join(seed_shape_names())} (docs/formats.md). Without it "
                         "or --seed-file: a blank page."),
        ] = None,
        seed_file: Annotated[
            Path | None,
            typer.Option("--seed-file", metavar="FILE",
                         help="Start from a drawing in a .json, .ndjson or .svg file."),
        ] = None,
        count: Annotated[
            int, typer.Option("-n", "--count", help="How many sketches (several: a grid).")
        ] = 1,
        model: Annotated[
            list[str] | None,
            typer.Option("--model", "-m", metavar="NAME|PATH",
                         help="Sketch-RNN to continue the seed: store name, 'default', model "
                         "dir or .gen.json (repeatable: one response each, round robin).",
                         show_default="the embedded 'default' model"),
        ] = None,
        class_name: Annotated[
            str | None,
            typer.Option("--class", metavar="CLASS",
                         help="Draw this class of a class-conditional model (`vinci models "
                         "list` shows the default's classes).",
                         show_default="random on a blank page, the best fit to a seed"),
        ] = None,
        agent: Annotated[
            Path | None,
            typer.Option("--agent", metavar="RUN_DIR", help="Roll out a trained agent instead."),
        ] = None,
        trust_run: Annotated[
            bool, typer.Option("--trust-run", help="With --agent: let the run's config.json "
                               "name its reward by module:attr or file.py:attr (code; only "
                               "for runs from a source you trust, docs/security.md).")
        ] = False,
        temperature: Annotated[
            float | None, typer.Option("--temperature", "-t", help="Sampling temperature.",
                                       show_default="0.5")
        ] = None,
        guidance: Annotated[
            float | None, typer.Option("--guidance", metavar="W",
                                       help="Class guidance of a class-conditional model: "
                                       "each step's pen and stroke-component choice pushed "
                                       "away from the model given no class by W "
                                       "(docs/pretrain.md; more recognisable, less varied; "
                                       "0 = plain sampling).",
                                       show_default="the model's own weight for each "
                                       "class, else 1, for a model with classes such as the "
                                       "default; 0 without")
        ] = None,
        seed_value: Annotated[
            int | None, typer.Option("--seed", min=0,
                                     help="Seed of the random draws (repeats a run).",
                                     show_default="fresh entropy each run")
        ] = None,
        max_len: Annotated[
            int | None, typer.Option("--max-len", help="Most new rows per drawing.",
                                     show_default="the model's max_seq_len")
        ] = None,
        size: Annotated[
            float | None, typer.Option("--size", help="Seed-shape size in pixels across.",
                                       show_default=f"{DEFAULT_SIZE:g}")
        ] = None,
        points: Annotated[
            int | None, typer.Option("--points", help="Sample points of the seed shape.",
                                     show_default="the shape's own")
        ] = None,
        png_size: Annotated[
            int | None, typer.Option("--png-size", help="Side of a picture (or grid cell) in px.",
                                     show_default=str(RenderStyle.size))
        ] = None,
        line_width: Annotated[
            float | None, typer.Option("--line-width", help="Line width in output pixels.",
                                       show_default=str(RenderStyle.line_width))
        ] = None,
        border: Annotated[
            int | None, typer.Option("--border", help="Blank margin around a drawing, in px.",
                                     show_default=str(RenderStyle.border))
        ] = None,
        columns: Annotated[
            int | None, typer.Option("--columns", help="Grid columns.",
                                     show_default="a square grid")
        ] = None,
        color: Annotated[
            str | None, typer.Option("--color", help="Line colour (a CSS colour name or #hex).",
                                     show_default=RenderStyle.color)
        ] = None,
        seed_color: Annotated[
            str | None, typer.Option("--seed-color", help="Colour of the seed's lines.",
                                     show_default=RenderStyle.seed_color)
        ] = None,
        plain: Annotated[
            bool, typer.Option("--plain", help="Black on white, the seed in black too.")
        ] = False,
        dots: Annotated[
            bool, typer.Option("--dots", help="Draw one-point strokes (taps) as dots; by "
                               "default they are pen-up moves and draw nothing.")
        ] = False,
        paper: Annotated[
            str | None, typer.Option("--paper", help="Plotter output: A3, A4, A5, A6, letter "
                                     "(add -landscape) or WxHmm.", show_default="A4")
        ] = None,
        margin: Annotated[
            float | None, typer.Option("--margin", help="Plotter output: margin in mm.",
                                       show_default=str(PlotStyle.margin))
        ] = None,
        pen: Annotated[
            str | None, typer.Option("--pen", help="Plotter output: pen lift by a 'z' axis "
                                     "or a 'servo' (M3/M5 + dwell).", show_default="z")
        ] = None,
    ) -> None:
        """Draw on a blank page or continue a seed with Sketch-RNN models or a trained agent,
        and write the pictures."""
        check_output_path(output)
        if count < 1:
            raise InputError(f"-n/--count must be at least 1, got {count}")
        style = {"size": png_size, "line_width": line_width, "border": border,
                 "columns": columns, "color": color, "seed_color": seed_color,
                 "plain": plain or None, "dots": dots or None}
        st = make_style(**style)  # bad style options fail before any drawing
        plotting = output.suffix.lower() in PLOTTER_SUFFIXES
        if not plotting and (paper, margin, pen) != (None, None, None):
            raise InputError("--paper, --margin and --pen go with a .gcode or .hpgl output")
        plot = make_plot_style(paper, margin, pen) if plotting else None
        if plotting and count != 1:
            raise InputError(f"a plotter file holds one drawing; -n/--count {count} must be 1")
        limits.check("file_sketches", count, f"-n/--count {count}")
        if max_len is not None:
            limits.check("sketch_rows", max_len, f"--max-len {max_len}")
        if output.suffix.lower() not in (".json", *PLOTTER_SUFFIXES):
            # The GIF's frames are only known once drawn: write_sketches checks them again.
            check_picture(count, st, f"--png-size {st.size} with -n {count}")
        seed = read_seed(seed_shape_name, seed_file, size, points)
        if trust_run and agent is None:
            raise InputError("--trust-run goes with --agent RUN_DIR")
        records = drawings(seed, count, model or (), agent, temperature, seed_value, max_len,
                           trust=trust_run, class_name=class_name, guidance=guidance)
        write(output, records, plot_style=plot, **style)
