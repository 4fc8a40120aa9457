"""`vinci models`: the model store (import, list, pull, show, export)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table
from rich.text import Text

from vinci_cli.cli.common import console, err_console, is_tty

models_app = typer.Typer(
    # plain click help: rich mode shows a <bool> placeholder on flags and eats [brackets]
    rich_markup_mode=None,
    name="models",
    help="The Sketch-RNN model store ($VINCI_HOME/models) and the embedded default model.",
    no_args_is_help=True,
)


def _size(n: int) -> str:
    return f"{n / 1e6:.1f} MB" if n >= 1e5 else f"{n / 1e3:.0f} kB"


@models_app.command("import")
def import_cmd(
    file: Annotated[
        Path, typer.Argument(help="A sketch-rnn-js .gen.json file (or a Vinci model dir).")
    ],
    name: Annotated[
        str | None, typer.Option("--name", help="Store name (default: the file name).")
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace an entry of that name.")] = False,
) -> None:
    """Import a sketch-rnn-js .gen.json decoder into the store (Vinci's own format)."""
    from vinci_cli.model import store

    info = store.import_model(file, name=name, overwrite=force)
    console.print(
        f"imported {info.name} ({info.kind}, H={info.dec_rnn_size}) to {info.path}", markup=False
    )


@models_app.command("list")
def list_cmd(
    as_json: Annotated[
        bool, typer.Option("--json", help="Print a JSON list instead of a table.")
    ] = False,
) -> None:
    """List the models in the store (and the embedded default, when it is built in)."""
    from vinci_cli.model import store

    infos = store.list_models()
    if as_json:
        typer.echo(json.dumps([i.to_dict() for i in infos]))
        return
    if not infos:
        console.print(
            f"no models in {store.models_dir()} (try `vinci models pull sheep` or "
            "`vinci models import FILE.gen.json`)",
            markup=False,
        )
        return
    table = Table("name", "kind", "H", "M", "layer norm", "scale", "max len", "classes",
                  "source", "size")
    for i in infos:
        table.add_row(  # names and sources come from files: plain text, never markup
            Text(i.name),
            Text(i.kind),
            str(i.dec_rnn_size),
            str(i.num_mixture),
            "yes" if i.layer_norm else "no",
            f"{i.scale_factor:.4g}",
            str(i.max_seq_len),
            Text(" ".join(i.classes) if i.classes else "—"),
            Text(i.source),
            _size(i.size_bytes),
        )
    console.print(table)


@models_app.command("show")
def show_cmd(
    name: Annotated[str, typer.Argument(help="Store name, 'default', or a model path.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Show one model's configuration and provenance."""
    from vinci_cli.model import store

    info = store.model_info(name)
    model = store.load_model(name)
    doc = {**info.to_dict(), "config": model.config.to_dict(), "metadata": model.metadata}
    if as_json:
        typer.echo(json.dumps(doc))
        return
    for key, value in info.to_dict().items():
        console.print(f"{key:>13}: {value}", markup=False)
    console.print(f"{'config':>13}: {json.dumps(model.config.to_dict())}", markup=False)
    if model.metadata:
        console.print(f"{'metadata':>13}: {json.dumps(model.metadata)}", markup=False)


@models_app.command("pull")
def pull_cmd(
    name: Annotated[str, typer.Argument(help="Class name, e.g. sheep (downloads NAME.gen.json).")],
    store_name: Annotated[
        str | None, typer.Option("--name", help="Store it under this name instead.")
    ] = None,
    url_base: Annotated[
        str | None,
        typer.Option(
            "--url-base",
            help="Download from this folder URL instead of the public sketch-rnn bucket.",
        ),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace an entry of that name.")] = False,
) -> None:
    """Download a public sketch-rnn-js model into the store."""
    from rich.progress import BarColumn, DownloadColumn, Progress, TextColumn

    from vinci_cli.model import store

    kwargs = {} if url_base is None else {"url_base": url_base}
    with Progress(
        TextColumn(f"{name}.gen.json"),
        BarColumn(),
        DownloadColumn(),
        console=err_console,
        disable=not is_tty(),
        transient=True,
    ) as bar:
        task = bar.add_task("download", total=None)

        def progress(done: int, total: int | None) -> None:
            bar.update(task, completed=done, total=total)

        info = store.pull(name, store_name=store_name, overwrite=force, progress=progress, **kwargs)
    console.print(f"pulled {info.name} (H={info.dec_rnn_size}) to {info.path}", markup=False)


@models_app.command("export")
def export_cmd(
    name: Annotated[str, typer.Argument(help="Store name or model path.")],
    output: Annotated[Path, typer.Option("--output", "-o", help="The .gen.json file to write.")],
) -> None:
    """Export an unconditional LSTM decoder to the sketch-rnn-js .gen.json format."""
    from vinci_cli.model import store

    path = store.export(name, output)
    console.print(f"exported {name} to {path}", markup=False)


def register(app: typer.Typer) -> None:
    app.add_typer(models_app, name="models")
