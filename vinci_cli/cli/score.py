"""`vinci score`: the per-step negative log-likelihood of sketches under models."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from vinci_cli.cli.common import console


def register(app: typer.Typer) -> None:
    @app.command("score")
    def score(
        sketch: Annotated[Path, typer.Argument(help="A sketch JSON file (one sketch or a list).")],
        model: Annotated[
            list[str],
            typer.Option(
                "--model", "-m", help="Store name, 'default', model dir or .gen.json (repeatable)."
            ),
        ],
        as_json: Annotated[
            bool, typer.Option("--json", help="One JSON object per model and sketch, per line.")
        ] = False,
    ) -> None:
        """Score sketches: nll = total NLL per step (pixel-space offsets, docs/sketch_rnn.md).

        Prints one line per model and sketch, models outer; with --json each line is
        {"model": NAME, "nll": X, "steps": n+1}, plus "sketch": INDEX when the file holds
        several sketches. The lowest nll is the best-fitting model.
        """
        from vinci_cli.model.scoring import ScoringBank
        from vinci_cli.model.store import load_model
        from vinci_cli.sketch.formats import read_sketches

        records = read_sketches(sketch)
        models = [load_model(spec) for spec in model]
        nll = ScoringBank(models).nll([r.strokes for r in records])
        for i, spec in enumerate(model):
            for j, rec in enumerate(records):
                doc = {"model": spec, "nll": float(nll[i, j]), "steps": len(rec.strokes) + 1}
                if len(records) > 1:
                    doc["sketch"] = j
                if as_json:
                    typer.echo(json.dumps(doc))
                else:
                    where = f" sketch {j}" if len(records) > 1 else ""
                    console.print(
                        f"{spec}{where}: nll {doc['nll']:.6f} per step over {doc['steps']} steps",
                        markup=False,
                    )
