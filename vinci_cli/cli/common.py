"""What every command shares: the stderr console, the error boundary, option helpers."""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import typer
from rich.console import Console
from rich.text import Text
from typer.core import TyperGroup

from vinci_cli.errors import VinciError, one_line

# soft_wrap keeps each error on one line whatever the terminal width; emoji=False: user text
# such as ``./nope.py:smile`` prints as typed (rich would turn ``:smile:`` into an emoji).
err_console = Console(stderr=True, soft_wrap=True, highlight=False, emoji=False)
console = Console(highlight=False, emoji=False)


@dataclass
class _State:
    verbose: bool = False


STATE = _State()


class DeviceChoice(StrEnum):
    """Where torch runs: ``auto`` picks CUDA when present."""

    auto = "auto"
    cpu = "cpu"
    cuda = "cuda"


def error_line(message: str) -> Text:
    """``error: MESSAGE`` as rich Text: the message (user text, a plugin's words) is never
    read as markup or emoji, and always one line."""
    return Text.assemble(("error:", "bold red"), " ", one_line(message))


def fail(message: str, code: int) -> None:
    """Print one error line to stderr and exit with ``code`` (CLI layer only)."""
    err_console.print(error_line(message))
    raise typer.Exit(code)


def _pass_through() -> tuple[type[BaseException], ...]:
    # Typer's own exit/usage exceptions; newer Typer vendors click, older ones import it.
    kinds: list[type[BaseException]] = [typer.Exit, typer.Abort]
    if hasattr(typer, "TyperException"):
        kinds.append(typer.TyperException)
    try:
        import click

        kinds += [click.exceptions.Exit, click.ClickException, click.Abort]
    except ImportError:
        pass
    return tuple(kinds)


_PASS_THROUGH = _pass_through()


def _is_usage_error(exc: BaseException) -> bool:
    # Click's exceptions (vendored by newer Typer) carry a message and an exit code.
    return hasattr(exc, "format_message") and isinstance(getattr(exc, "exit_code", None), int)


class VinciGroup(TyperGroup):
    """The root group: the one place where engine errors become exit codes."""

    def main(self, *args: Any, standalone_mode: bool = True, **kwargs: Any) -> Any:
        """Run the CLI; usage errors print one line (not a panel) and exit 2."""
        try:
            rv = super().main(*args, standalone_mode=False, **kwargs)
        except typer.Abort:
            if not standalone_mode:
                raise
            err_console.print("aborted", markup=False)
            sys.exit(1)
        except Exception as exc:
            if not standalone_mode or not _is_usage_error(exc):
                raise
            ctx = getattr(exc, "ctx", None)
            where = f"{ctx.command_path}: " if ctx is not None else ""
            hint = f"(see '{ctx.command_path} --help')" if ctx is not None else ""
            err_console.print(error_line(f"{where}{exc.format_message()} {hint}"))
            sys.exit(exc.exit_code)
        if not standalone_mode:
            return rv
        sys.exit(rv if isinstance(rv, int) else 0)

    def invoke(self, ctx: typer.Context) -> Any:
        STATE.verbose = False
        try:
            return super().invoke(ctx)
        except _PASS_THROUGH:
            raise
        except VinciError as exc:
            if STATE.verbose:
                err_console.print_exception()
            fail(str(exc), exc.exit_code)
        except KeyboardInterrupt:
            err_console.print("interrupted", markup=False)
            raise typer.Exit(130) from None
        except OSError as exc:
            if STATE.verbose:
                err_console.print_exception()
            where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
            fail(f"{where}{exc.strerror or exc}", 1)
        except Exception as exc:
            if STATE.verbose:
                err_console.print_exception()
            hint = "" if STATE.verbose else " (run with --verbose for the traceback)"
            fail(f"internal error: {type(exc).__name__}: {exc}{hint}", 1)


def is_tty() -> bool:
    return sys.stderr.isatty()


def default_of(cls: type, name: str) -> Any:
    """The dataclass field's default, for help texts (the CLI never restates a default)."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            if f.default is not dataclasses.MISSING:
                return f.default
            if f.default_factory is not dataclasses.MISSING:
                return f.default_factory()
    raise KeyError(name)


def field_help(cls: type, name: str, text: str, preset: bool = False) -> str:
    """``text`` plus ``[default: X]`` read from the dataclass (and that a reward's preset may
    set it, for run options)."""
    value = default_of(cls, name)
    shown = "none" if value is None else ("()" if value == () else value)
    tail = "; a reward's preset may change it" if preset else ""
    return f"{text} [default: {shown}{tail}]"


def step_progress(label: str, text: str | None = None, *, transient: bool = False,
                  tty_only: bool = True) -> Any:
    """The rich progress bar of a long command on stderr: label, bar, n/total, an optional
    text template over the task's fields, elapsed and remaining time. With ``tty_only`` it
    stays silent when stderr is a log file (the command writes its own lines or files)."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns: list[Any] = [TextColumn(label), BarColumn(), MofNCompleteColumn()]
    if text is not None:
        columns.append(TextColumn(text))
    columns += [TimeElapsedColumn(), TimeRemainingColumn()]
    return Progress(*columns, console=err_console, transient=transient,
                    disable=tty_only and not is_tty())
