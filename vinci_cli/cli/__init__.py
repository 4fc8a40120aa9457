"""The ``vinci`` command line: one Typer app, a sub-module per area.

Commands raise :class:`vinci_cli.errors.VinciError`; :class:`~vinci_cli.cli.common.VinciGroup`
catches it once and prints one line to stderr.
"""

from __future__ import annotations

from typing import Annotated

import typer

from vinci_cli import __version__
from vinci_cli.cli import (
    classify,
    common,
    draw,
    finetune,
    models,
    pretrain,
    recogniser,
    rewards,
    score,
    studio,
    sweep,
    torrance,
    train,
)

app = typer.Typer(
    # plain click help: rich mode shows a <bool> placeholder on flags and eats [brackets]
    rich_markup_mode=None,
    name="vinci",
    cls=common.VinciGroup,
    help="Vinci: train, run and test creative sketching agents.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"vinci {__version__}")
        raise typer.Exit()


@app.callback()
def root(
    verbose: Annotated[
        bool, typer.Option("--verbose", "-v", help="Show full tracebacks on errors.")
    ] = False,
    version: Annotated[
        bool,
        typer.Option("--version", callback=_version, is_eager=True, help="Print the version."),
    ] = False,
) -> None:
    """Vinci: train, run and test creative sketching agents."""
    common.STATE.verbose = verbose


for module in (draw, score, models, pretrain, train, finetune, sweep, rewards, torrance,
               studio, recogniser, classify):
    module.register(app)


def main() -> None:
    """Console-script entry point."""
    app()
