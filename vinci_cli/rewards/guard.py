"""What may run as a reward, and the guard around every call into a plugin.

**The trust rule** (docs/security.md). A reward is named by a registered entry-point name,
``module:attr`` or ``path/file.py:attr``. Entry points are code the user installed; the
other two import code, so:

* a spec *read from data* (a run folder's ``config.json``) must be a registered name unless
  the user passes ``--trust-run`` (:func:`check_stored_spec`);
* a ``module:attr`` or ``file.py:attr`` spec, wherever it comes from, must name a reward
  *defined for Vinci* (:func:`refusal`): a Python function, a Python class whose instances
  are callable, or an instance of such a class; defined in the module or file the spec
  names (not imported into it: ``mod:os.system`` is refused); and not from Python's standard
  library, a library Vinci depends on, or a Vinci engine module. A standard-library or
  dependency module is refused before it is imported (:func:`refused_module`).

**The guard.** Every call into plugin code — its import, its factory, each reward call,
``reset()`` and ``last_components`` — runs with stdout sent to stderr (a plugin's prints
never corrupt ``--json`` output), and any exception it raises, ``SystemExit`` and other
``BaseException`` subclasses included (KeyboardInterrupt excepted: Ctrl-C still stops a
run), becomes a :class:`~vinci_cli.errors.PluginError` naming the plugin.
"""

from __future__ import annotations

import contextlib
import inspect
import sys
from collections.abc import Iterator
from typing import Any

from vinci_cli.errors import InputError, PluginError, describe_error

STDLIB = frozenset(sys.stdlib_module_names) | {"builtins", "__main__"}
"""Top-level modules of Python itself: never a reward plugin."""
LIBRARIES = frozenset({
    "numpy", "torch", "gymnasium", "typer", "click", "rich", "safetensors", "matplotlib",
    "PIL", "platformdirs", "pip", "setuptools", "pkg_resources", "_distutils_hack",
    "importlib_metadata", "pytest", "_pytest", "shellingham",
})
"""Libraries Vinci (or its tooling) depends on: code, but not reward plugins."""
VINCI_REWARD_MODULES = frozenset({"vinci_cli.rewards.builtin", "vinci_cli.creativity.rewards"})
"""The only Vinci modules a ``module:attr`` spec may name (the built-in rewards)."""


class UntrustedRewardError(InputError):
    """A run folder names code (``module:attr``, ``file.py:attr``) and the user did not
    pass ``--trust-run``."""


def refused_module(module_name: str) -> str | None:
    """Why ``module_name`` can hold no reward (checked before importing it), or None."""
    top = module_name.partition(".")[0]
    if top in STDLIB:
        what = "part of Python's standard library"
    elif top in LIBRARIES:
        what = "a library Vinci uses"
    elif top == "vinci_cli" and module_name not in VINCI_REWARD_MODULES:
        what = "a Vinci engine module"
    else:
        return None
    return f"{module_name} is {what}, not a reward plugin"


def _python_call(cls: type) -> bool:
    """The class's instances are callable through a ``def __call__`` (not a C slot)."""
    return inspect.isfunction(inspect.getattr_static(cls, "__call__", None))


def refusal(obj: Any, module_name: str) -> str | None:
    """Why ``obj`` (found in the module ``module_name``) may not be called as a reward, or
    None when it is a reward function, factory class or reward instance defined there."""
    if inspect.isfunction(obj):
        owner: Any = obj
    elif inspect.isclass(obj):
        if not _python_call(obj):
            return f"class {obj.__qualname__} has no __call__, so it makes no reward"
        owner = obj
    elif callable(obj) and _python_call(type(obj)) and not inspect.ismethod(obj):
        owner = type(obj)
    else:
        kind = type(obj).__name__
        return f"is a {kind}, not a reward function or class (def or class in Python)"
    defined = getattr(owner, "__module__", None) or "?"
    if defined != module_name:
        return f"is defined in {defined}, not in {module_name} (name where it is defined)"
    reason = refused_module(defined)
    return None if reason is None else f"comes from {reason}"


def check_stored_spec(spec: Any, registered: list[str], where: str, trust: bool) -> None:
    """A reward spec read from data (``where`` names the file and field): registered
    names pass; code (``module:attr``, ``file.py:attr``) only with ``trust``."""
    if trust or not isinstance(spec, str) or spec.strip() in registered:
        return
    raise UntrustedRewardError(
        f"{where} {spec!r}: a run folder may only name a registered reward (vinci rewards "
        "list), not code to import; pass --trust-run to load it if you trust the run's source")


@contextlib.contextmanager
def stdout_to_stderr() -> Iterator[None]:
    """Send prints to stderr while plugin code runs (stdout is the command's output)."""
    with contextlib.redirect_stdout(sys.stderr):
        yield


def failure(plugin: str, what: str, exc: BaseException) -> PluginError:
    """The PluginError for ``exc`` escaping plugin code (``what``: "raised", "factory
    raised", "failed to import X:")."""
    if isinstance(exc, SystemExit):
        return PluginError(plugin, f"{what} SystemExit (it called sys.exit({exc.code!r}))")
    return PluginError(plugin, f"{what} {describe_error(exc)}")


__all__ = ["LIBRARIES", "STDLIB", "UntrustedRewardError", "check_stored_spec", "failure",
           "refusal", "refused_module", "stdout_to_stderr"]
