"""Reward plugins: discovery through the entry-point group ``vinci.rewards``, lazy loading,
option conversion and the guard that turns every plugin failure into a PluginError.

The contract (README "Writing a reward", docs/rewards.md): an entry point loads either

* a **factory** — a class or a function — called with keyword options
  (``--reward-opt KEY=VALUE``, converted by the factory's annotations) that returns a
  callable ``reward(sketch) -> float``; or
* a **plain reward** ``reward(sketch) -> float`` that takes no options.

They are told apart by signature: a non-class callable whose only required parameter is
positional (the sketch) is a plain reward; anything else is a factory. A reward may have a
``reset()`` method (called at each episode start) and a ``description`` (else the first
line of its docstring is used in listings), and may set ``last_components`` (a mapping of
named floats) that the environment copies into ``info["reward_components"]`` and
``last_label`` (the class it recognised in the last sketch, or None), which ``vinci
finetune``'s class-rarity bonus counts.
"""

from __future__ import annotations

import enum
import hashlib
import importlib
import importlib.metadata as md
import importlib.util
import inspect
import math
import numbers
import re
import sys
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np

from vinci_cli.errors import InputError, PluginError, describe_error
from vinci_cli.rewards.guard import failure, refusal, refused_module, stdout_to_stderr
from vinci_cli.sketch.view import Sketch

GROUP = "vinci.rewards"

RewardFn = Callable[[Sketch], float]


# --------------------------------------------------------------------------- records


@dataclass(frozen=True)
class RewardInfo:
    """One row of ``vinci rewards list``."""

    name: str
    description: str
    package: str | None
    version: str | None
    status: Literal["ok", "broken"]
    error: str | None
    preset: dict[str, dict[str, Any]] = field(default_factory=dict)
    """The settings the reward is meant to be trained with (``[env]``/``[ddpg]``/``[train]``)."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class OptionSpec(NamedTuple):
    """One keyword option of a reward factory (from its signature)."""

    name: str
    type: str
    default: Any
    required: bool
    help: str = ""
    """What the option does, from the factory's docstrings (:func:`option_help`)."""


_NO_DEFAULT = inspect.Parameter.empty


class RewardSpecError(InputError):
    """A reward spec names nothing loadable; the message names the ``--reward`` flag, and
    :func:`reward_info` renames it for ``vinci rewards show``."""

    def __init__(self, spec: str, problem: str, where: str = "--reward") -> None:
        super().__init__(f"{where} {spec}: {problem}")
        self.spec, self.problem = spec, problem


# --------------------------------------------------------------------------- the guard


def check_value(plugin: str, value: Any) -> float:
    """A reward's return value as a finite float, else PluginError naming the plugin."""
    if type(value) is float and math.isfinite(value):  # the common case, fast
        return value
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise PluginError(plugin, f"returned {type(value).__name__} {value!r:.40}, not a number")
    try:
        out = float(value)
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # 10**400: OverflowError; a Real whose __float__ fails
        raise PluginError(plugin, f"returned {type(value).__name__} {value!r:.40}, not a "
                          f"float ({describe_error(exc)})") from None
    if not math.isfinite(out):
        raise PluginError(plugin, f"returned {out}, not a finite number")
    return out


class Reward:
    """A loaded reward: calls the plugin's callable and checks what comes back.

    Any exception raised inside the plugin (``SystemExit`` and other ``BaseException``
    subclasses too, KeyboardInterrupt excepted), and any NaN/inf/overflowing/non-number
    result, becomes a :class:`PluginError` that names the plugin; the plugin's prints go to
    stderr (:mod:`vinci_cli.rewards.guard`).
    """

    def __init__(
        self,
        name: str,
        fn: RewardFn,
        description: str = "",
        options: Mapping[str, Any] | None = None,
    ) -> None:
        self.name = name
        self.fn = fn
        self.description = description
        self.options = dict(options or {})

    def __call__(self, sketch: Sketch) -> float:
        try:
            with stdout_to_stderr():
                return check_value(self.name, self.fn(sketch))
        except (PluginError, KeyboardInterrupt):
            raise
        except BaseException as exc:
            raise failure(self.name, "raised", exc) from exc

    def reset(self) -> None:
        """Call the plugin's optional ``reset()`` (at each episode start)."""
        reset = getattr(self.fn, "reset", None)
        if reset is None or not callable(reset):
            return
        try:
            with stdout_to_stderr():
                reset()
        except (PluginError, KeyboardInterrupt):
            raise
        except BaseException as exc:
            raise failure(self.name, "reset() raised", exc) from exc

    @property
    def components(self) -> dict[str, float] | None:
        """The plugin's ``last_components`` (named parts of the last reward), if it has any."""
        try:
            with stdout_to_stderr():
                comps = getattr(self.fn, "last_components", None)
                if not comps:
                    return None
                return {str(k): check_value(self.name, v) for k, v in dict(comps).items()}
        except (PluginError, KeyboardInterrupt):
            raise
        except BaseException as exc:
            raise failure(self.name, "bad last_components:", exc) from exc

    @property
    def label(self) -> str | None:
        """The plugin's ``last_label`` (the class it recognised last), if it names one."""
        try:
            with stdout_to_stderr():
                value = getattr(self.fn, "last_label", None)
        except (PluginError, KeyboardInterrupt):
            raise
        except BaseException as exc:
            raise failure(self.name, "bad last_label:", exc) from exc
        if value is not None and not isinstance(value, str):
            raise PluginError(self.name, "last_label must be a string or None, got "
                              f"{type(value).__name__}")
        return value

    def score_each(self, drawings: list[np.ndarray],
                   n_seeds: list[int]) -> tuple[list[float], list[str | None]]:
        """Each finished stroke-3 drawing's reward, scored afresh (``reset()`` before each:
        they are separate episodes), and the class the reward recognised in it (None: none,
        or a reward that does not say). ``n_seeds[i]``: drawing i's seed rows."""
        scores, labels = [], []
        for d, n in zip(drawings, n_seeds, strict=True):
            self.reset()
            scores.append(float(self(Sketch.from_strokes(d, n_seed=n))))
            labels.append(self.label)
        return scores, labels

    @property
    def reports_labels(self) -> bool:
        """Whether the plugin has a ``last_label`` at all (a class-rarity bonus needs one)."""
        return hasattr(self.fn, "last_label")

    def __repr__(self) -> str:
        return f"Reward({self.name!r}, options={self.options!r})"


# --------------------------------------------------------------------------- discovery


def _entry_points() -> dict[str, list[md.EntryPoint]]:
    """Entry points of the group by name (nothing is imported), sorted by name."""
    found: dict[str, list[md.EntryPoint]] = {}
    for ep in md.entry_points(group=GROUP):
        same = found.setdefault(ep.name, [])
        if all(other.value != ep.value for other in same):
            same.append(ep)
    return dict(sorted(found.items()))


def reward_names() -> list[str]:
    """Names of the registered rewards, sorted (no plugin is imported)."""
    return list(_entry_points())


def _dist_of(ep: md.EntryPoint) -> tuple[str | None, str | None]:
    dist = getattr(ep, "dist", None)
    if dist is None:
        return None, None
    try:
        return dist.metadata["Name"], dist.version
    except Exception:
        return None, None


def _load_entry_point(name: str, eps: list[md.EntryPoint]) -> Any:
    if len(eps) > 1:
        owners = ", ".join(f"{_dist_of(ep)[0] or '?'} ({ep.value})" for ep in eps)
        raise PluginError(name, f"registered by several packages: {owners}")
    try:
        with stdout_to_stderr():
            obj = eps[0].load()
    except KeyboardInterrupt:
        raise
    except BaseException as exc:
        raise failure(name, f"failed to import {eps[0].value}:", exc) from exc
    if not callable(obj):
        raise PluginError(name, f"{eps[0].value} is a {type(obj).__name__}, not callable")
    return obj


def _load_file(path: Path, attr: str, spec: str) -> Any:
    if not path.is_file():
        raise RewardSpecError(spec, f"file {path} not found")
    digest = hashlib.sha1(str(path.resolve()).encode()).hexdigest()[:12]
    mod_name = f"vinci_user_reward_{path.stem}_{digest}"
    module = sys.modules.get(mod_name)
    if module is None:
        mspec = importlib.util.spec_from_file_location(mod_name, path)
        if mspec is None or mspec.loader is None:
            raise RewardSpecError(spec, f"{path} is not a Python file")
        module = importlib.util.module_from_spec(mspec)
        try:
            with stdout_to_stderr():
                mspec.loader.exec_module(module)
        except KeyboardInterrupt:
            raise
        except BaseException as exc:
            raise failure(spec, f"failed to import {path}:", exc) from exc
        sys.modules[mod_name] = module
    return _get_attr(module, attr, spec)


def _load_module(module_name: str, attr: str, spec: str) -> Any:
    refused = refused_module(module_name)
    if refused is not None:  # before importing it: an import runs the module's code
        raise RewardSpecError(spec, refused)
    try:
        with stdout_to_stderr():
            module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name and (module_name == exc.name or module_name.startswith(exc.name + ".")):
            raise RewardSpecError(spec, f"no module named {module_name!r}") from exc
        raise PluginError(spec, f"failed to import {module_name}: {describe_error(exc)}") from exc
    except KeyboardInterrupt:
        raise
    except BaseException as exc:
        raise failure(spec, f"failed to import {module_name}:", exc) from exc
    return _get_attr(module, attr, spec)


def _get_attr(module: types.ModuleType, attr: str, spec: str) -> Any:
    obj: Any = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise RewardSpecError(spec, f"{module.__name__} has no attribute {attr!r}")
        obj = getattr(obj, part)
    if not callable(obj):
        raise RewardSpecError(spec, f"{attr} is a {type(obj).__name__}, not callable")
    refused = refusal(obj, module.__name__)
    if refused is not None:  # only a reward defined for Vinci is ever called
        raise RewardSpecError(spec, f"{attr} {refused}")
    return obj


def resolve(spec: str) -> tuple[str, Any, str | None, str | None]:
    """``(name, object, package, version)`` for a registered name, ``module:attr`` or
    ``path/to/file.py:attr``; InputError if it names nothing."""
    spec = spec.strip()
    eps = _entry_points()
    if spec in eps:
        package, version = _dist_of(eps[spec][0])
        return spec, _load_entry_point(spec, eps[spec]), package, version
    if ":" in spec:
        where, _, attr = spec.rpartition(":")
        if not attr or not where:
            raise RewardSpecError(spec, "expected MODULE:ATTR or FILE.py:ATTR")
        if where.endswith(".py") or "/" in where or "\\" in where:
            return spec, _load_file(Path(where).expanduser(), attr, spec), None, None
        return spec, _load_module(where, attr, spec), None, None
    valid = ", ".join(eps) or "none installed"
    raise RewardSpecError(
        spec, f"unknown reward (registered: {valid}; "
        "or give MODULE:ATTR or FILE.py:ATTR)"
    )


# --------------------------------------------------------------------------- signatures


def _signature(obj: Any) -> inspect.Signature | None:
    try:
        return inspect.signature(obj)
    except (TypeError, ValueError):
        return None


def is_plain_reward(obj: Any) -> bool:
    """True for ``reward(sketch)`` (one required positional parameter, not a class)."""
    if isinstance(obj, type):
        return False
    sig = _signature(obj)
    if sig is None:
        return False
    positional = (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
    required = [
        p
        for p in sig.parameters.values()
        if p.default is _NO_DEFAULT
        and p.kind not in (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)
    ]
    return len(required) == 1 and required[0].kind in positional


def _type_hints(obj: Any) -> dict[str, Any]:
    target = obj.__init__ if isinstance(obj, type) else obj
    try:
        return typing.get_type_hints(target)
    except Exception:
        return {}


def _type_name(hint: Any) -> str:
    if hint is _NO_DEFAULT or hint is None:
        return "any"
    origin = typing.get_origin(hint)
    if origin is Literal:
        return "|".join(str(a) for a in typing.get_args(hint))
    if origin in (typing.Union, types.UnionType):
        return " | ".join(_type_name(a) for a in typing.get_args(hint))
    if hint is type(None):
        return "None"
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return "|".join(str(m.value) for m in hint)
    return getattr(hint, "__name__", str(hint))


def factory_options(obj: Any) -> list[OptionSpec]:
    """The keyword options a factory takes (empty for a plain reward)."""
    if is_plain_reward(obj):
        return []
    sig = _signature(obj)
    if sig is None:
        return []
    hints = _type_hints(obj)
    docs = option_help(obj)
    out = []
    for p in sig.parameters.values():
        if p.kind in (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD):
            continue
        hint = hints.get(p.name, p.annotation)
        if hint is _NO_DEFAULT and p.default is not _NO_DEFAULT and p.default is not None:
            hint = type(p.default)
        default = None if p.default is _NO_DEFAULT else p.default
        out.append(OptionSpec(p.name, _type_name(hint), default, p.default is _NO_DEFAULT,
                              docs.get(p.name, "")))
    return out


_DOC_ITEM = re.compile(r"``(\w+)``\s*:\s*(.+?)(?=;\s*``\w+``\s*:|\n\s*\n|$)", re.S)
_ARGS_ITEM = re.compile(r"^\s{0,8}(\w+)(?:\s*\([^)]*\))?:\s*(.+)$")


def option_help(obj: Any) -> dict[str, str]:
    """Each option's one-line description from the factory's docstrings (the class's and
    its ``__init__``'s): items of the form ``NAME: text`` with NAME in double backticks
    (separated by ``;`` or a blank line), or a Google-style ``Args:`` section
    (docs/rewards.md)."""
    docs = [inspect.getdoc(obj) or ""]
    init = getattr(obj, "__init__", None) if inspect.isclass(obj) else None
    if init is not None and init is not object.__init__:
        docs.append(inspect.getdoc(init) or "")
    out: dict[str, str] = {}
    for doc in docs:
        for name, text in _DOC_ITEM.findall(doc):
            out.setdefault(name, " ".join(text.split()).rstrip(";."))
        lines = doc.splitlines()
        if "Args:" in (ln.strip() for ln in lines):
            start = [ln.strip() for ln in lines].index("Args:") + 1
            for ln in lines[start:]:
                if ln.strip() and not ln.startswith((" ", "\t")):
                    break
                m = _ARGS_ITEM.match(ln)
                if m:
                    out.setdefault(m.group(1), m.group(2).strip())
    return out


_TRUE = {"1", "true", "yes", "on", "y", "t"}
_FALSE = {"0", "false", "no", "off", "n", "f"}


def convert(value: Any, hint: Any) -> Any:
    """Convert an option value (usually a string from ``--reward-opt``) to ``hint``.

    Supports bool, int, float, str, Path, Literal, Enum and ``X | None``; raises ValueError.
    """
    if hint is _NO_DEFAULT or hint is Any:
        return value
    origin = typing.get_origin(hint)
    if origin is Literal:
        choices = typing.get_args(hint)
        for c in choices:
            if value == c or (isinstance(value, str) and str(c) == value):
                return c
        raise ValueError(f"expected one of {', '.join(map(str, choices))}")
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(hint)
        if type(None) in args and (value is None or str(value).lower() in ("none", "null")):
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return convert(value, a)
            except ValueError as exc:
                errors.append(str(exc))
        raise ValueError("; ".join(errors) or "no matching type")
    if hint is bool:
        if isinstance(value, bool):
            return value
        text = str(value).strip().lower()
        if text in _TRUE:
            return True
        if text in _FALSE:
            return False
        raise ValueError("expected a boolean (true/false)")
    if hint is int:
        if isinstance(value, bool):
            raise ValueError("expected an integer")
        if isinstance(value, numbers.Integral):
            return int(value)
        try:
            return int(str(value).strip())
        except ValueError:
            raise ValueError("expected an integer") from None
    if hint is float:
        if isinstance(value, bool):
            raise ValueError("expected a number")
        try:
            return float(value)
        except (TypeError, ValueError):
            raise ValueError("expected a number") from None
    if hint is str:
        return str(value)
    if hint is Path:
        return Path(str(value)).expanduser()
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        for m in hint:
            if value == m or str(value) in (str(m.value), m.name):
                return m
        raise ValueError(f"expected one of {', '.join(str(m.value) for m in hint)}")
    if isinstance(hint, type):
        if isinstance(value, hint):
            return value
        try:
            return hint(value)
        except Exception as exc:
            raise ValueError(f"expected {_type_name(hint)}: {exc}") from None
    return value


def build(name: str, obj: Any, options: Mapping[str, Any] | None = None) -> RewardFn:
    """Turn a loaded entry-point object into a reward callable, applying ``options``."""
    return _build(name, obj, options)[0]


def _build(
    name: str, obj: Any, options: Mapping[str, Any] | None
) -> tuple[RewardFn, dict[str, Any]]:
    """``(reward callable, the converted options)``."""
    options = dict(options or {})
    if is_plain_reward(obj):
        if options:
            raise InputError(
                f"--reward-opt: reward {name!r} takes no options (got {', '.join(options)})"
            )
        return obj, {}
    sig = _signature(obj)
    if sig is None:
        raise PluginError(name, "its factory has no inspectable signature")
    params = sig.parameters
    var_kw = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    named = {
        n: p
        for n, p in params.items()
        if p.kind not in (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)
    }
    unknown = sorted(set(options) - set(named))
    if unknown and not var_kw:
        valid = ", ".join(named) or "none"
        raise InputError(
            f"--reward-opt {unknown[0]}: unknown option for reward {name!r} (valid: {valid})"
        )
    hints = _type_hints(obj)
    kwargs: dict[str, Any] = {}
    for key, value in options.items():
        p = named.get(key)
        hint = hints.get(key, p.annotation if p is not None else _NO_DEFAULT)
        if hint is _NO_DEFAULT and p is not None and p.default not in (_NO_DEFAULT, None):
            hint = type(p.default)
        try:
            kwargs[key] = convert(value, hint)
        except ValueError as exc:
            raise InputError(f"--reward-opt {key}={value!r} for reward {name!r}: {exc}") from None
    missing = [n for n, p in named.items() if p.default is _NO_DEFAULT and n not in kwargs]
    if missing:
        raise InputError(f"--reward-opt: reward {name!r} needs option(s) {', '.join(missing)}")
    try:
        with stdout_to_stderr():
            fn = obj(**kwargs)
    except (InputError, PluginError, KeyboardInterrupt):
        raise
    except ValueError as exc:
        if not kwargs:  # its own defaults fail: the plugin is broken, not the user's input
            raise PluginError(name, f"factory raised {describe_error(exc)}") from exc
        given = ", ".join(f"{k}={v!r}" for k, v in options.items())
        raise InputError(
            f"--reward-opt {given} for reward {name!r}: {' '.join(str(exc).split())}"
        ) from exc
    except BaseException as exc:
        raise failure(name, "factory raised", exc) from exc
    if not callable(fn):
        raise PluginError(name, f"factory returned a {type(fn).__name__}, not a callable")
    return fn, kwargs


def describe(obj: Any, fn: Any = None) -> str:
    """A reward's ``description`` attribute, else its factory's docstring's first line."""
    for candidate in (fn, obj):
        text = getattr(candidate, "description", None) if candidate is not None else None
        if isinstance(text, str) and text.strip():
            return " ".join(text.split())
    for candidate in (obj, fn):
        doc = inspect.getdoc(candidate) if candidate is not None else None
        if doc and doc.strip():
            return doc.strip().splitlines()[0].strip()
    return ""


# --------------------------------------------------------------------------- public API


def load_reward(spec: str | RewardFn, options: Mapping[str, Any] | None = None) -> Reward:
    """Load a reward by registered name, ``module:attr`` or ``file.py:attr`` (or wrap a
    callable given directly), build it with ``options`` and guard it."""
    if callable(spec) and not isinstance(spec, str):
        name = getattr(spec, "__name__", type(spec).__name__)
        fn, kwargs = _build(name, spec, options)
        return Reward(name, fn, describe(spec, fn), kwargs)
    name, obj, _, _ = resolve(spec)
    fn, kwargs = _build(name, obj, options)
    return Reward(name, fn, describe(obj, fn), kwargs)


def probe_sketch() -> Sketch:
    """The small fixed drawing the listing calls every reward on (a triangle and a tail)."""
    s3 = np.array(
        [[0, 0, 0], [30, 0, 0], [-15, 26, 0], [-15, -26, 1], [40, 10, 0], [20, 5, 1]],
        dtype=np.float32,
    )
    return Sketch.from_strokes(s3)


def _check(
    name: str, load: Callable[[], Any], package: str | None, version: str | None
) -> tuple[RewardInfo, Any]:
    """Load, build with default options and call once on the probe sketch."""
    description, obj = "", None
    try:
        obj = load()
        description = describe(obj)
        # a factory with required options cannot be built blind; a "heavy" one (it loads
        # models: seconds per listing) is only imported, as flake8 lists its plugins
        if getattr(obj, "heavy", False) or any(o.required for o in factory_options(obj)):
            try:
                preset = preset_of(name, obj)
            except PluginError as exc:
                return RewardInfo(name, description, package, version, "broken",
                                  exc.reason), obj
            return RewardInfo(name, description, package, version, "ok", None, preset), obj
        fn = build(name, obj, {})
        description = describe(obj, fn)
        reward = Reward(name, fn, description)
        reward.reset()
        reward(probe_sketch())
    except (PluginError, InputError) as exc:
        reason = exc.reason if isinstance(exc, PluginError) else str(exc)
        return RewardInfo(name, description, package, version, "broken", reason), obj
    except Exception as exc:  # a broken plugin never breaks the listing
        error = describe_error(exc)
        return RewardInfo(name, description, package, version, "broken", error), obj
    try:
        preset = preset_of(name, obj)
    except PluginError as exc:
        return RewardInfo(name, description, package, version, "broken", exc.reason), obj
    return RewardInfo(name, description, package, version, "ok", None, preset), obj


PRESET_SECTIONS = ("env", "ddpg", "train")


def preset_of(name: str, obj: Any) -> dict[str, dict[str, Any]]:
    """The ``preset`` attribute of a reward factory or function, checked and copied:
    ``{"env": {...}, "ddpg": {...}, "train": {...}}`` (any part may be missing)."""
    preset = getattr(obj, "preset", None)
    if preset is None:
        return {}
    if not isinstance(preset, Mapping):
        raise PluginError(name, "preset must be a mapping of sections, "
                          f"got {type(preset).__name__}")
    out: dict[str, dict[str, Any]] = {}
    for section, table in preset.items():
        if section not in PRESET_SECTIONS:
            raise PluginError(name, f"preset section {section!r} is not one of "
                              f"{', '.join(PRESET_SECTIONS)}")
        if not isinstance(table, Mapping) or not all(isinstance(k, str) for k in table):
            raise PluginError(name, f"preset section {section!r} must map field names to values")
        out[section] = dict(table)
    return out


def reward_preset(spec: str) -> dict[str, dict[str, Any]]:
    """The preset of the reward ``spec`` names (a registered name, module:attr, file:attr)."""
    name, obj, _, _ = resolve(spec)
    return preset_of(name, obj)


def _inspect(name: str, eps: list[md.EntryPoint]) -> RewardInfo:
    package, version = _dist_of(eps[0])
    return _check(name, lambda: _load_entry_point(name, eps), package, version)[0]


def list_rewards() -> list[RewardInfo]:
    """Every registered reward, sorted by name, each loaded and called once on
    :func:`probe_sketch` to know whether it works (a broken one is marked, not raised)."""
    return [_inspect(name, eps) for name, eps in _entry_points().items()]


def reward_info(spec: str) -> tuple[RewardInfo, list[OptionSpec], str]:
    """``(info, options, kind)`` of one reward for ``vinci rewards show``; kind is
    ``"factory"``, ``"plain"`` or ``"unknown"`` (it did not load). InputError if the spec
    names nothing."""
    eps = _entry_points()
    if spec in eps:
        package, version = _dist_of(eps[spec][0])
        info, obj = _check(spec, lambda: _load_entry_point(spec, eps[spec]), package, version)
    else:
        try:
            _, found, _, _ = resolve(spec)
        except RewardSpecError as exc:  # the user typed a name, not a --reward flag
            raise RewardSpecError(exc.spec, exc.problem, where="reward") from None
        info, obj = _check(spec, lambda: found, None, None)
    if obj is None:
        return info, [], "unknown"
    kind = "plain" if is_plain_reward(obj) else "factory"
    return info, factory_options(obj), kind
