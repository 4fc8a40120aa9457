"""The configuration tree of a training run: ``[env]``, ``[ddpg]``, ``[train]``.

A run is three frozen dataclasses, one per TOML section, none restating another's field:
:class:`~vinci_cli.rl.env.SketchEnvConfig` (the MDP: reward, strokes, offsets, encoder),
:class:`~vinci_cli.rl.ddpg.DDPGConfig` (the networks, their optimisers and the exploration
noise) and :class:`TrainConfig` (the schedule: episodes, batches, replay, checkpoints,
evaluation). :func:`resolve` layers four sources, each over the one before::

    dataclass defaults  <  the reward's preset  <  --config FILE  <  command-line flags

and records where every value came from (``RunConfig.sources``), so an error names the
place to fix (``--tau``, ``[ddpg] tau in FILE``, ``preset of reward 'black-pixels'``) and a
run's ``config.json`` says which values were chosen and which were defaults. A reward's
preset is its ``preset`` attribute (docs/rewards.md), as RL Baselines3 Zoo keeps one
hyperparameter entry per environment.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tomllib
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Literal, get_args, get_origin

from vinci_cli import limits
from vinci_cli.errors import FieldError, InputError
from vinci_cli.rewards.guard import check_stored_spec
from vinci_cli.rewards.registry import reward_names, reward_preset
from vinci_cli.rl.ddpg import DDPGConfig
from vinci_cli.rl.env import SketchEnvConfig
from vinci_cli.sketch.shapes import seed_spec

FORMAT_NAME = "vinci-run"
FORMAT_VERSION = 2
"""config.json of a run: version 2 holds the [env]/[ddpg]/[train] tree; version 1 (no
``format`` key) held one flat TrainConfig and is converted on load."""

Source = Literal["default", "preset", "file", "flag"]


@dataclass(frozen=True)
class TrainConfig:
    """The training schedule of a run (Lillicrap et al. 2015 / SB3 values unless noted)."""

    episodes: int = 100
    """Episodes to train (the paper: 100 for black-pixels, 20 for pixels)."""
    seed: int = 0
    """Master seed: networks, noise, replay sampling and episode resets derive from it."""
    seed_shapes: tuple[str, ...] = ()
    """Seed shapes (``vinci draw --help`` lists them) episodes start from, round robin, each
    ``NAME``, ``NAME@SIZE`` (pixels across) or ``blank``; empty: a blank page. Training on
    seeds is what a Torrance-style test asks of an agent (``vinci train --battery``)."""
    device: str = "auto"
    """``auto``, ``cpu`` or ``cuda`` for the networks."""
    threads: int | None = None
    """torch CPU threads; None: torch's default, every core. Alone on this 2-core machine two
    threads train 1.3× faster than one (docs/benchmarks.md); beside other busy processes they
    are 10× slower, so give 1 to each of several runs at once (``notes`` warns when the
    machine is busy). A seeded run repeats exactly at the same thread count."""
    batch_size: int = 64
    """Minibatch of each gradient step (Lillicrap et al.: 64)."""
    buffer_size: int = 100_000
    """Replay capacity in transitions (Lillicrap et al.: 10⁶; 100 episodes × 200 strokes
    fill 20,000, so 10⁵ holds every transition of the paper's runs)."""
    learning_starts: int = 256
    """Environment steps collected before the first gradient step (SB3's name)."""
    train_freq: int = 1
    """Environment steps between gradient phases (1 = per-step updates, Algorithm 1)."""
    gradient_steps: int = 1
    """Gradient steps per phase."""
    actor_init: str | None = None
    """Model spec (``vinci models list``) whose decoder initialises the actor, or None."""
    checkpoint_every: int = 10
    """Episodes between checkpoints (one is always written at the end and on Ctrl-C)."""
    eval_every: int = 5
    """Episodes between greedy evaluations of the target actor; the best one is kept as the
    run's ``best`` checkpoint (SB3's EvalCallback). Not in the paper, whose curves show the
    last actor; DDPG's final actor can sit on a bad swing of an oscillation."""
    eval_episodes: int = 1
    """Greedy target-actor episodes per evaluation (deterministic from a blank page, so
    one suffices there; more with ``seed_shapes``)."""
    threshold: float = 0.9
    """Reward that counts as solved for ``episodes_to_threshold``."""

    def __post_init__(self) -> None:
        # lists come back from JSON/TOML; the frozen config keeps a tuple
        object.__setattr__(self, "seed_shapes", tuple(self.seed_shapes))
        positive = ("episodes", "batch_size", "buffer_size", "train_freq", "gradient_steps",
                    "checkpoint_every", "eval_every", "eval_episodes")
        for name in positive:
            if getattr(self, name) < 1:
                raise FieldError("train", name, f"must be >= 1, got {getattr(self, name)}")
        if self.seed < 0:
            raise FieldError("train", "seed", f"must be >= 0, got {self.seed}")
        too_many = limits.problem("episodes", self.episodes)
        if too_many:
            raise FieldError("train", "episodes", too_many)
        if self.learning_starts < 0:
            raise FieldError("train", "learning_starts",
                             f"must be >= 0, got {self.learning_starts}")
        if self.threads is not None and self.threads < 1:
            raise FieldError("train", "threads", f"must be >= 1, got {self.threads}")
        if self.device not in ("auto", "cpu", "cuda") and not self.device.startswith("cuda:"):
            raise FieldError("train", "device", f"must be auto, cpu or cuda, got {self.device!r}")
        if not math.isfinite(self.threshold):
            raise FieldError("train", "threshold", f"must be finite, got {self.threshold}")
        for name in self.seed_shapes:
            try:
                seed_spec(name)
            except InputError as exc:
                raise FieldError("train", "seed_shapes", str(exc)) from None

    def episode_seed_strokes(self, episode: int) -> Any:
        """The seed drawing episode ``episode`` (0-based) starts from, or None."""
        if not self.seed_shapes:
            return None
        seed = seed_spec(self.seed_shapes[episode % len(self.seed_shapes)])
        return seed if len(seed) else None


SECTIONS: dict[str, type] = {"env": SketchEnvConfig, "ddpg": DDPGConfig, "train": TrainConfig}


@dataclass(frozen=True)
class RunConfig:
    """The three sections of a run and the source of every value (``"ddpg.tau": "flag"``)."""

    env: SketchEnvConfig = field(default_factory=SketchEnvConfig)
    ddpg: DDPGConfig = field(default_factory=DDPGConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    sources: Mapping[str, str] = field(default_factory=dict)
    """``section.field`` → ``default`` / ``preset`` / ``file`` / ``flag`` (all fields)."""

    def section(self, name: str) -> Any:
        return getattr(self, name)

    def to_dict(self) -> dict[str, Any]:
        """Every resolved value (JSON types) and its source, as config.json holds them."""
        out: dict[str, Any] = {"format": FORMAT_NAME, "format_version": FORMAT_VERSION}
        for name in SECTIONS:
            out[name] = _jsonable(self.section(name))
        out["sources"] = {key: self.sources.get(key, "default") for key in _all_keys()}
        return out

    def replace(self, section: str, **changes: Any) -> RunConfig:
        """A copy with fields of one section replaced (validated as any other source)."""
        new = _build(section, {**_values(self.section(section)), **changes},
                     lambda name: f"{section}.{name}")
        return dataclasses.replace(self, **{section: new})

    def notes(self) -> list[str]:
        """One-line remarks on a valid but doubtful configuration (the CLI prints them)."""
        out = []
        if self.train.threads is None and _busy():
            out.append("other processes are keeping the CPU busy; with every core in use, "
                       "training slows down many times over when they compete: give "
                       "--threads 1 (or stop them)")
        steps = self.train.episodes * self.env.max_strokes
        if steps < self.train.learning_starts:
            out.append(f"this run is too short to learn: {self.train.episodes} episodes × "
                       f"{self.env.max_strokes} strokes = {steps} steps, and updates start "
                       f"after learning_starts = {self.train.learning_starts}; the agent "
                       "will stay untrained")
        return out


# ---------------------------------------------------------------- building and checking


def _busy() -> bool:
    """Whether the 1-minute load average already fills a core (POSIX only)."""
    try:
        return os.getloadavg()[0] >= 1.0
    except (AttributeError, OSError):
        return False


def _all_keys() -> list[str]:
    return [f"{s}.{f.name}" for s, cls in SECTIONS.items() for f in fields(cls)]


def field_keys() -> list[str]:
    """Every ``section.field`` of the tree (``ddpg.tau``, ``env.snap``, ...)."""
    return _all_keys()


def field_type(key: str) -> Any:
    """The type hint of ``section.field`` (KeyError for a key not in the tree)."""
    section, _, name = key.partition(".")
    if section not in SECTIONS:
        raise KeyError(key)
    return _hints(SECTIONS[section])[name]


def _values(obj: Any) -> dict[str, Any]:
    return {f.name: getattr(obj, f.name) for f in fields(obj)}


def _jsonable(obj: Any) -> dict[str, Any]:
    out = {}
    for name, value in _values(obj).items():
        if isinstance(value, tuple):
            value = list(value)
        elif isinstance(value, Mapping):
            value = dict(value)
        elif callable(value):
            value = getattr(value, "__name__", repr(value))
        out[name] = value
    return out


def _hints(cls: type) -> dict[str, Any]:
    module = __import__(cls.__module__, fromlist=["_"])
    return typing.get_type_hints(cls, vars(module))


def _type_text(hint: Any) -> str:
    origin = get_origin(hint)
    if origin is Literal:
        return " or ".join(repr(a) for a in get_args(hint))
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_text(a) for a in get_args(hint))
    if hint is type(None):
        return "none"
    if origin is tuple:
        return "a list of names"
    if origin in (Mapping, dict) or hint in (dict, Mapping):
        return "a table"
    if origin is Callable or hint is Callable:
        return "a callable"
    return {int: "an integer", float: "a number", bool: "true or false", str: "a string"}.get(
        hint, getattr(hint, "__name__", str(hint)))


def _check_type(value: Any, hint: Any) -> tuple[bool, Any]:
    """``(ok, value)`` with ints widened to floats where a float is wanted."""
    origin = get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        for arg in get_args(hint):
            ok, out = _check_type(value, arg)
            if ok:
                return True, out
        return False, value
    if hint is type(None):
        return value is None, value
    if origin is Literal:
        return value in get_args(hint) and not isinstance(value, bool), value
    if hint is bool:
        return isinstance(value, bool), value
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool), value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            return False, value
        return True, float(value)
    if hint is str:
        return isinstance(value, str), value
    if origin is tuple:
        ok = isinstance(value, list | tuple) and all(isinstance(v, str) for v in value)
        return ok, tuple(value) if ok else value
    if origin in (Mapping, dict) or hint in (dict, Mapping):
        return isinstance(value, Mapping), value
    if origin is Callable or hint is Callable:
        return callable(value), value
    return True, value


def _build(section: str, values: Mapping[str, Any], label: Callable[[str], str]) -> Any:
    return build_section(SECTIONS[section], section, values, label)


def build_section(cls: type, section: str, values: Mapping[str, Any],
                  label: Callable[[str], str]) -> Any:
    """The frozen dataclass ``cls`` of TOML table ``[section]`` from ``values``: unknown
    keys, wrong types and the dataclass's own checks all become one InputError naming
    ``label(field)`` (``vinci train``'s sections; ``vinci finetune --config``'s
    ``[finetune]``)."""
    hints = _hints(cls)
    unknown = sorted(set(values) - set(hints))
    if unknown:
        raise InputError(f"{label(unknown[0])}: unknown field of [{section}] "
                         f"(valid: {', '.join(sorted(hints))})")
    checked = {}
    for name, value in values.items():
        ok, value = _check_type(value, hints[name])
        if not ok:
            raise InputError(f"{label(name)}: must be {_type_text(hints[name])}, "
                             f"got {values[name]!r}")
        if isinstance(value, float) and not math.isfinite(value):
            raise InputError(f"{label(name)}: must be a finite number, got {value}")
        checked[name] = value
    try:
        return cls(**checked)
    except FieldError as exc:
        raise InputError(f"{label(exc.name)}: {exc.problem}") from None


def _check_together(cfg: RunConfig, label: Callable[[str], str]) -> None:
    """Options that are only wrong in combination, named together."""
    ddpg, env, train = cfg.ddpg, cfg.env, cfg.train
    offset_sigma = ddpg.noise_offset_sigma if ddpg.noise_offset_sigma is not None \
        else ddpg.noise_sigma
    key = "ddpg.noise_offset_sigma" if ddpg.noise_offset_sigma is not None \
        else "ddpg.noise_sigma"
    if offset_sigma > 1.0:
        raise InputError(
            f"{label(key)}: the offset noise σ {offset_sigma:g} (action units) is "
            f"{offset_sigma * env.max_offset:g} px, larger than {label('env.max_offset')} = "
            f"{env.max_offset:g} px: every step would be clipped to the edge")
    if train.batch_size > train.buffer_size:
        raise InputError(f"{label('train.batch_size')} = {train.batch_size} is larger than "
                         f"{label('train.buffer_size')} = {train.buffer_size}")


# ---------------------------------------------------------------- sources


class Layer(typing.NamedTuple):
    """One source of values: ``{"env": {...}, "ddpg": {...}, "train": {...}}``."""

    kind: Source
    values: Mapping[str, Mapping[str, Any]]
    label: Callable[[str, str], str]
    """``label(section, field)`` → where a value came from, for messages."""


def _flag_label(section: str, name: str) -> str:
    if section == "env" and name not in ("reward", "max_strokes", "max_offset", "model"):
        return f"--env-opt {name}"
    return "--" + name.replace("_", "-")


def flag_layer(values: Mapping[str, Mapping[str, Any]]) -> Layer:
    """Command-line values (None = not given) as the top layer."""
    kept = {s: {k: v for k, v in (values.get(s) or {}).items() if v is not None}
            for s in SECTIONS}
    return Layer("flag", kept, _flag_label)


def read_toml(path: str | Path) -> dict[str, Any]:
    """A ``--config`` TOML file as a dict (size-limited read); InputError naming the file."""
    p = Path(path)
    try:
        return tomllib.loads(limits.read_bytes(p, f"--config {str(p)!r}").decode("utf-8"))
    except FileNotFoundError:
        raise InputError(f"--config {str(p)!r}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"--config {str(p)!r}: is a folder, not a TOML file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"--config {str(p)!r}: not valid TOML ({exc})") from None
    except RecursionError:  # tomllib recurses once per level of [[[ or {a={
        raise InputError(f"--config {str(p)!r}: nested too deeply to read") from None
    except OSError as exc:
        raise InputError(f"--config {str(p)!r}: cannot be read ({exc.strerror or exc})") from None


def file_layer(path: str | Path, notes: list[str] | None = None) -> Layer:
    """A TOML file with ``[env]``, ``[ddpg]``, ``[train]`` tables (or the old flat layout,
    converted with a deprecation note appended to ``notes``)."""
    p = Path(path)
    values = sections_of(read_toml(p), f"--config {str(p)!r}", notes)
    return Layer("file", values, lambda s, n: f"[{s}] {n} in {p}")


def preset_layer(reward: Any) -> Layer:
    """The reward's own preset (empty for a callable or a reward without one)."""
    name = reward if isinstance(reward, str) else getattr(reward, "__name__", "reward")
    preset = reward_preset(reward) if isinstance(reward, str) else {}
    bad = sorted(set(preset) - set(SECTIONS))
    if bad:
        raise InputError(f"preset of reward {name!r}: unknown section {bad[0]!r} "
                         "(valid: env, ddpg, train)")
    return Layer("preset", preset, lambda s, n: f"preset of reward {name!r}: [{s}] {n}")


def sections_of(data: Mapping[str, Any], where: str,
                notes: list[str] | None = None) -> dict[str, dict[str, Any]]:
    """``{"env", "ddpg", "train"}`` tables from a parsed file; the flat layout of Vinci ≤ 0.1
    (top-level keys, ``[env_options]``, ``[reward_options]``, ``[ddpg]``) is converted."""
    out: dict[str, dict[str, Any]] = {s: {} for s in SECTIONS}
    flat = {k: v for k, v in data.items() if k not in SECTIONS}
    for s in SECTIONS:
        table = data.get(s, {})
        if not isinstance(table, Mapping):
            raise InputError(f"{where}: [{s}] must be a table, got {table!r}")
        out[s].update(table)
    owners = {f.name: s for s, cls in SECTIONS.items() for f in fields(cls)}
    # the training schedule lived in [ddpg] before the tree had a [train] table
    moved = sorted(k for k in out["ddpg"] if owners.get(k) == "train")
    for key in moved:
        out["train"].setdefault(key, out["ddpg"].pop(key))
    if moved and notes is not None:
        notes.append(f"{where}: {', '.join(moved)} belong to [train] now, not [ddpg] "
                     "(deprecated)")
    if not flat:
        return out
    for key, value in flat.items():
        if key == "env_options" and isinstance(value, Mapping):
            out["env"].update(value)
        elif key in owners:
            out[owners[key]][key] = value
        else:
            raise InputError(f"{where}: unknown key {key!r} (valid sections: [env], [ddpg], "
                             f"[train]; fields: {', '.join(sorted(owners))})")
    if notes is not None:
        notes.append(f"{where}: top-level keys are deprecated; put them in [env], [ddpg] and "
                     f"[train] tables ({', '.join(sorted(flat))})")
    return out


def resolve(layers: list[Layer], reward: Any = None, with_preset: bool = True) -> RunConfig:
    """The run configuration from ``layers`` (lowest first) over the defaults, with the
    preset of the reward in effect inserted right above the defaults (``with_preset``).

    The reward is the highest layer's ``env.reward`` (or ``reward``, or the default).
    """
    if reward is None:
        reward = next((lay.values["env"]["reward"] for lay in reversed(layers)
                       if "reward" in (lay.values.get("env") or {})),
                      SketchEnvConfig().reward)
    stack = [preset_layer(reward), *layers] if with_preset else list(layers)
    merged: dict[str, dict[str, Any]] = {s: {} for s in SECTIONS}
    origin: dict[str, Layer] = {}
    for lay in stack:
        for s in SECTIONS:
            for name, value in (lay.values.get(s) or {}).items():
                merged[s][name] = value
                origin[f"{s}.{name}"] = lay

    def label(key: str) -> str:
        s, _, name = key.partition(".")
        lay = origin.get(key)
        return lay.label(s, name) if lay is not None else f"[{s}] {name} (default)"

    built = {s: _build(s, merged[s], lambda n, s=s: label(f"{s}.{n}")) for s in SECTIONS}
    sources = {key: (origin[key].kind if key in origin else "default") for key in _all_keys()}
    cfg = RunConfig(**built, sources=sources)
    _check_together(cfg, label)
    return cfg


def load_run_config(run_dir: str | Path, notes: list[str] | None = None,
                    trust: bool = False) -> RunConfig:
    """The :class:`RunConfig` saved in ``run_dir/config.json`` (either format version).

    A run folder is data: its ``[env] reward`` must be a registered reward name unless
    ``trust`` (``--trust-run``) allows the ``module:attr`` / ``file.py:attr`` it names, and
    even then only a reward defined for Vinci is loaded (:mod:`vinci_cli.rewards.guard`).
    UntrustedRewardError (an InputError) otherwise; nothing is imported before the check.
    """
    p = Path(run_dir) / "config.json"
    if not p.is_file():
        raise InputError(f"run directory {str(run_dir)!r}: no config.json (not a Vinci run?)")
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (ValueError, RecursionError) as exc:
        raise InputError(f"{str(p)!r}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise InputError(f"{str(p)!r}: not a run configuration")
    if data.get("format") == FORMAT_NAME:
        if data.get("format_version") != FORMAT_VERSION:
            raise InputError(f"{str(p)!r}: run format version {data.get('format_version')!r} "
                             f"(this Vinci reads {FORMAT_VERSION})")
        tables = {s: data.get(s) or {} for s in SECTIONS}
        sources = data.get("sources") or {}
    elif isinstance(data.get("train"), Mapping):  # format 1: one flat TrainConfig
        old = dict(data["train"])
        env = dict(old.pop("env_options", None) or {})
        for key in ("reward", "reward_options", "max_strokes", "max_offset"):
            if key in old:
                env[key] = old.pop(key)
        flat_ddpg = dict(old.pop("ddpg", None) or {})
        tables = sections_of({**old, **flat_ddpg, "env_options": env}, str(p))
        sources = {}
    else:
        raise InputError(f"{str(p)!r}: not a Vinci run configuration")
    reward = tables["env"].get("reward") if isinstance(tables["env"], Mapping) else None
    if reward is not None:
        check_stored_spec(reward, reward_names(), f"{str(p)!r}: [env] reward", trust)
    layer = Layer("file", tables, lambda s, n: f"[{s}] {n} in {p}")
    cfg = resolve([layer], with_preset=False)  # a saved run holds every value it used
    kept = {k: str(sources.get(k, "default")) for k in _all_keys()}
    return dataclasses.replace(cfg, sources=kept)


__all__ = ["FORMAT_VERSION", "SECTIONS", "Layer", "RunConfig", "TrainConfig", "field_keys",
           "field_type", "file_layer", "flag_layer", "load_run_config", "preset_layer", "resolve",
           "sections_of"]
