"""`vinci rewards list|show`: the reward plugins found through the entry-point group
``vinci.rewards`` (built-ins and installed plugins alike)."""

from __future__ import annotations

import json
import textwrap
from typing import Annotated

import typer
from rich.table import Table

from vinci_cli.cli.common import console

NARROW = 110
"""Below this many columns `rewards list` prints a block a reward instead of the table."""

rewards_app = typer.Typer(
    # plain click help: rich mode shows a <bool> placeholder on flags and eats [brackets]
    rich_markup_mode=None,
    name="rewards",
    help="Reward plugins: list them, show one's options.",
    no_args_is_help=True,
)


@rewards_app.command("list")
def list_cmd(
    as_json: Annotated[
        bool, typer.Option("--json", help="Print a JSON list instead of a table.")
    ] = False,
) -> None:
    """List every reward plugin: name, description, package, version, status.

    Each plugin is loaded and tried once on a small sketch; a broken one is marked with its
    error and the others are listed as usual.
    """
    from vinci_cli.rewards import list_rewards

    infos = list_rewards()
    if as_json:
        typer.echo(json.dumps([i.to_dict() for i in infos], indent=2))
        return
    if console.width < NARROW:
        # a five-column table folds each description over many lines here: one block a reward
        console.print("[bold]Rewards[/] (entry-point group vinci.rewards)")
        for i in infos:
            where = f"{i.package} {i.version}" if i.package else "not packaged"
            ok = "[green]ok[/]" if i.status == "ok" else "[red]broken[/]"
            console.print(f"\n[bold]{_esc(i.name)}[/]  {_esc(where)}  {ok}", soft_wrap=True)
            texts = [i.description] if i.status == "ok" else [i.description,
                                                                 f"error: {i.error or ''}"]
            for text in texts:
                console.print(textwrap.fill(text, console.width - 1, initial_indent="  ",
                                            subsequent_indent="  "), markup=False,
                              soft_wrap=True)
        return
    table = Table(title="Rewards (entry-point group vinci.rewards)")
    for column in ("name", "description", "package", "version", "status"):
        table.add_column(column, overflow="fold")
    for i in infos:
        status = "[green]ok[/]" if i.status == "ok" else f"[red]broken[/]: {_esc(i.error or '')}"
        table.add_row(_esc(i.name), _esc(i.description), _esc(i.package or ""),
                      _esc(i.version or ""), status)
    console.print(table)


@rewards_app.command("show")
def show_cmd(
    name: Annotated[
        str, typer.Argument(help="A registered reward name, MODULE:ATTR or FILE.py:ATTR.")
    ],
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of text.")] = False,
) -> None:
    """Show one reward: description, package, status, options (types, defaults)."""
    from vinci_cli.rewards import reward_info

    info, options, kind = reward_info(name)
    if as_json:
        out = info.to_dict() | {
            "kind": kind,
            "options": [
                {"name": o.name, "type": o.type, "default": o.default, "required": o.required,
                 "help": o.help}
                for o in options
            ],
        }
        typer.echo(json.dumps(out, indent=2, default=str))
        return
    console.print(f"[bold]{_esc(info.name)}[/]  {_esc(info.description)}")
    where = f"{info.package} {info.version}" if info.package else "not packaged (loaded by path)"
    console.print(f"package: {_esc(where)}")
    status = "[green]ok[/]" if info.status == "ok" else f"[red]broken[/]: {_esc(info.error or '')}"
    console.print(f"status: {status}")
    _print_preset(info.preset)
    if kind == "plain":
        console.print("options: none (a plain reward(sketch) function)")
        return
    if not options:
        console.print("options: none")
        return
    table = Table(title="options (--reward-opt KEY=VALUE)")
    for column in ("option", "type", "default", "what it does"):
        table.add_column(column, overflow="fold")
    for o in options:
        default = "(required)" if o.required else repr(o.default)
        table.add_row(_esc(o.name), _esc(o.type), _esc(default), _esc(o.help or "-"))
    console.print(table)


def _print_preset(preset: dict[str, dict[str, object]]) -> None:
    """The reward's training preset as the TOML tables it stands for."""
    if not any(preset.values()):
        console.print("preset: none (trained with the defaults)")
        return
    console.print("preset (applied by vinci train under --config and flags):")
    for section, table in preset.items():
        if table:
            console.print(f"  \\[{section}]", highlight=False)
            for key, value in table.items():
                console.print(f"  {_esc(key)} = {_esc(json.dumps(value))}")


def _esc(text: str) -> str:
    from rich.markup import escape

    return escape(text)


def register(app: typer.Typer) -> None:
    app.add_typer(rewards_app, name="rewards")
