"""Typed exceptions raised by the engine.

The engine never exits the process; the CLI catches :class:`VinciError` once and maps
``exit_code`` to the process status (2 for bad usage or input, 1 for failures).
"""

from __future__ import annotations


class VinciError(Exception):
    """Base class of every error Vinci reports to the user as one line."""

    exit_code: int = 1


class InputError(VinciError, ValueError):
    """Bad user input: a file, an option or a value that cannot be used."""

    exit_code = 2


class FieldError(InputError):
    """A configuration field holds a bad value; the config resolver names its source."""

    def __init__(self, section: str, name: str, problem: str) -> None:
        super().__init__(f"[{section}] {name}: {problem}")
        self.section, self.name, self.problem = section, name, problem


class DataFormatError(InputError):
    """A data file (npz, ndjson, sketch JSON, SVG) is missing, corrupt or holds bad values."""


class ModelFormatError(InputError):
    """A model file or store entry is malformed (wrong shapes, NaN, truncated)."""


class ModelNotFoundError(InputError):
    """A model name or path that resolves to nothing."""


class PluginError(VinciError):
    """A reward plugin failed to load, raised, or returned a bad value."""

    def __init__(self, plugin: str, reason: str) -> None:
        super().__init__(f"reward plugin {plugin!r}: {reason}")
        self.plugin = plugin
        self.reason = reason


class TrainingError(VinciError):
    """Training stopped because something went wrong (divergence, NaN loss...)."""


class NotBuiltError(VinciError):
    """A feature that this version of Vinci does not provide yet."""


def one_line(text: object) -> str:
    """``text`` with every run of whitespace (newlines too) made one space: each error is
    printed on one line, whatever a plugin or a library put in its message."""
    return " ".join(str(text).split())


def describe_error(exc: BaseException) -> str:
    """``Type: message`` of a foreign exception, on one line (``Type`` alone when empty)."""
    text = one_line(exc)
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
