"""Seeds × settings of a training run on Ray Tune (``vinci sweep``, docs/sweep.md).

A sweep is a :class:`SweepSpec`: the base configuration layers of ``vinci train``, the seeds
(a grid axis, so every trial repeats exactly on a CPU), grid axes (``ddpg.tau=0.01,0.05``),
sampled axes (``ddpg.actor_lr=loguniform:1e-5:1e-3``) and a search (``grid``, ``random``,
``optuna``). Every trial's :class:`~vinci_cli.rl.config.RunConfig` is built through
:func:`~vinci_cli.rl.config.resolve` before Ray starts (``optuna``: its bounds), so a bad
key or value is one line and nothing runs. Ray Tune's ``Tuner`` runs the trials: a
function trainable calls :func:`~vinci_cli.rl.trainer.train` and reports each episode.
The sweep folder::

    sweep.json         the spec (``vinci sweep --resume DIR`` reads it)
    trials.json        every trial started so far: name, setting, seed
    trials/NAME/       an ordinary run directory (vinci evaluate, vinci draw --agent)
    results.csv        one row per trial, sorted by the metric
    summary.json       per setting: mean, std, min, max over seeds, successes
    curves.png         final reward against episodes per setting, mean ± std over seeds

A resumed sweep skips trials whose summary.json is complete, resumes those with a
checkpoint (``train(..., resume=True)``) and restarts the others. Ray and Optuna are the
optional extra ``vinci[sweep]``; they are imported inside the functions that need them.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import shutil
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from vinci_cli import folders
from vinci_cli.errors import InputError, VinciError, describe_error, one_line
from vinci_cli.rewards.registry import reward_info
from vinci_cli.rl import trainer
from vinci_cli.rl.config import (
    Layer,
    RunConfig,
    field_keys,
    field_type,
    resolve,
)
from vinci_cli.seeding import derive_seed

FORMAT_NAME = "vinci-sweep"
FORMAT_VERSION = 1
SEARCHES = ("grid", "random", "optuna")
METRICS = ("eval_reward", "final_eval_reward", "final_reward", "best_reward")
"""summary.json fields of a trial a sweep can rank by (higher is better)."""
DISTRIBUTIONS = ("uniform", "loguniform", "randint")
INSTALL_HINT = ("vinci sweep needs Ray Tune, which is not installed: "
                "pip install 'vinci[sweep]' (or: pip install 'ray[tune]' optuna)")
_FIXED = ("train.seed", "train.threads", "env.reward_options")
"""Keys a sweep sets itself (``--seeds``, ``--cpus-per-trial``) or spells ``reward.KEY``."""


class MissingDependencyError(VinciError):
    """An optional extra (Ray Tune, Optuna) is not installed."""

    exit_code = 2


def require_ray() -> None:
    """MissingDependencyError (one line, how to install) unless Ray Tune imports."""
    try:
        import ray.tune  # noqa: F401  (the optional extra vinci[sweep])
    except ImportError:
        raise MissingDependencyError(INSTALL_HINT) from None


# ---------------------------------------------------------------- the spec


class Axis(NamedTuple):
    """One swept key: grid ``values`` or a distribution ``dist`` from ``low`` to ``high``."""

    key: str
    values: tuple[Any, ...] = ()
    dist: str | None = None
    low: float = 0.0
    high: float = 0.0


@dataclass(frozen=True)
class SweepSpec:
    """Everything a sweep runs (``sweep.json`` holds it for ``--resume``)."""

    layers: tuple[Layer, ...] = ()
    """The base configuration: ``--config FILE`` and the flags, lowest first."""
    seeds: tuple[int, ...] = (0,)
    """Master seeds (``train.seed``): a grid axis under every search."""
    grid: tuple[Axis, ...] = ()
    """Grid axes; every combination is a setting."""
    sample: tuple[Axis, ...] = ()
    """Sampled axes (``random``: seeded draws; ``optuna``: its sampler)."""
    samples: int = 1
    """Draws of the sampled axes per grid combination (random) or Optuna trials."""
    search: str = "grid"
    """``grid``, ``random`` or ``optuna``."""
    metric: str = "eval_reward"
    """The trial summary field the results are sorted by (higher is better)."""
    cpus_per_trial: int = 1
    """Ray CPUs per trial, and its torch threads (``train.threads``)."""
    success: float = 0.9
    """A seed succeeds when its metric reaches this value."""

    def __post_init__(self) -> None:
        if self.search not in SEARCHES:
            raise InputError(f"--search {self.search!r}: must be one of {', '.join(SEARCHES)}")
        if self.metric not in METRICS:
            raise InputError(f"--metric {self.metric!r}: must be one of {', '.join(METRICS)}")
        if self.cpus_per_trial < 1:
            raise InputError(f"--cpus-per-trial: must be >= 1, got {self.cpus_per_trial}")
        if self.samples < 1:
            raise InputError(f"--samples: must be >= 1, got {self.samples}")
        if not self.seeds:
            raise InputError("--seeds: give at least one seed")
        if self.search == "grid" and self.sample:
            raise InputError("--sample needs --search random or --search optuna")
        if self.search == "grid" and self.samples != 1:
            raise InputError("--samples needs --search random or --search optuna")
        if self.search != "grid" and not self.sample:
            raise InputError(f"--search {self.search} needs at least one --sample KEY=DIST")
        keys = [a.key for a in (*self.grid, *self.sample)]
        twice = sorted({k for k in keys if keys.count(k) > 1})
        if twice:
            raise InputError(f"--grid/--sample {twice[0]}: swept twice")


def parse_seeds(text: str) -> tuple[int, ...]:
    """``0-4`` (inclusive), ``0,2,5`` or ``3`` → the seeds, in order, without repeats."""
    out: list[int] = []
    try:
        for part in text.split(","):
            lo, sep, hi = part.strip().partition("-")
            first, last = int(lo), int(hi) if sep else int(lo)
            if first < 0 or last < first:
                raise ValueError
            out += [s for s in range(first, last + 1) if s not in out]
    except ValueError:
        raise InputError(f"--seeds {text!r}: expected seeds >= 0 as 0-4 or 0,2,5") from None
    return tuple(out)


def _check_key(key: str, option: str) -> None:
    section, _, name = key.partition(".")
    if section == "reward" and name:
        return
    if key in field_keys() and key not in _FIXED:
        return
    valid = ", ".join(k for k in field_keys() if k not in _FIXED)
    why = {"train.seed": " (use --seeds)", "train.threads": " (use --cpus-per-trial)",
           "env.reward_options": " (use reward.KEY)"}.get(key, "")
    raise InputError(f"{option} {key!r}: not a field of the run configuration{why} "
                     f"(valid: reward.KEY, {valid})")


def _members(hint: Any) -> tuple[Any, ...]:
    import types
    import typing

    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return tuple(m for a in typing.get_args(hint) for m in _members(a))
    return (hint,)


def parse_value(key: str, text: str) -> Any:
    """``text`` as the type of ``key`` (the config's own check then judges it);
    a reward option stays a string (the reward converts it, as ``--reward-opt``)."""
    text = text.strip()
    if key.startswith("reward."):
        return text
    for hint in _members(field_type(key)):
        if hint is type(None) and text.lower() in ("none", "null"):
            return None
        if hint is bool and text.lower() in ("true", "false"):
            return text.lower() == "true"
        for kind in (int, float):
            if hint is kind:
                try:
                    return kind(text)
                except ValueError:
                    pass
        if getattr(hint, "__origin__", None) is tuple:
            return tuple(t for t in text.split("+") if t)
    return text


def parse_grid(item: str) -> Axis:
    """``--grid KEY=V1,V2`` → an axis of parsed values."""
    key, sep, values = item.partition("=")
    key = key.strip()
    if not sep or not key or not values.strip():
        raise InputError(f"--grid {item!r}: expected KEY=V1,V2")
    _check_key(key, "--grid")
    return Axis(key, tuple(parse_value(key, v) for v in values.split(",")))


def parse_sample(item: str) -> Axis:
    """``--sample KEY=loguniform:1e-5:1e-3`` (uniform, loguniform, randint [low, high))."""
    key, sep, spec = item.partition("=")
    key = key.strip()
    parts = spec.split(":")
    if not sep or not key or len(parts) != 3 or parts[0] not in DISTRIBUTIONS:
        raise InputError(f"--sample {item!r}: expected KEY=DIST:LOW:HIGH with DIST one of "
                         f"{', '.join(DISTRIBUTIONS)}")
    _check_key(key, "--sample")
    if key.startswith("reward."):
        raise InputError(f"--sample {key}: a reward option takes --grid (its type is the "
                         "reward's)")
    try:
        low, high = float(parts[1]), float(parts[2])
    except ValueError:
        raise InputError(f"--sample {item!r}: LOW and HIGH must be numbers") from None
    if not (math.isfinite(low) and math.isfinite(high) and low < high) or (
            parts[0] == "loguniform" and low <= 0):
        raise InputError(f"--sample {item!r}: needs LOW < HIGH (both > 0 for loguniform)")
    return Axis(key, (), parts[0], low, high)


# ---------------------------------------------------------------- trials


class Trial(NamedTuple):
    """One run of the sweep: a setting at one seed."""

    name: str
    setting: dict[str, Any]
    seed: int
    config: RunConfig


def _text(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, tuple | list):
        return "+".join(map(str, value))
    return str(value).lower() if isinstance(value, bool) or value is None else str(value)


def setting_label(setting: Mapping[str, Any]) -> str:
    """``ddpg.tau=0.01 env.snap=true`` (``base`` for the base configuration alone)."""
    return " ".join(f"{k}={_text(v)}" for k, v in setting.items()) or "base"


def trial_name(setting: Mapping[str, Any], seed: int) -> str:
    """A folder name from the setting's values and the seed (a hash keeps it unique)."""
    slug = "_".join(f"{k.split('.')[-1]}-{_text(v)}" for k, v in setting.items()) or "base"
    slug = "".join(ch if ch.isalnum() or ch in "-_." else "-" for ch in slug)[:60]
    digest = hashlib.sha1(json.dumps(setting, sort_keys=True, default=str).encode()).hexdigest()
    return f"{slug}-{digest[:6]}-seed{seed}"


def trial_config(spec: SweepSpec, setting: Mapping[str, Any], seed: int) -> RunConfig:
    """The trial's configuration: the base layers, then the setting, seed and threads."""
    base = resolve(list(spec.layers))
    tree: dict[str, dict[str, Any]] = {"env": {}, "ddpg": {}, "train": {}}
    options = dict(base.env.reward_options)
    for key, value in setting.items():
        section, _, name = key.partition(".")
        if section == "reward":
            options[name] = value
        else:
            tree[section][name] = value
    if options != dict(base.env.reward_options):
        tree["env"]["reward_options"] = options
    tree["train"].update(seed=seed, threads=spec.cpus_per_trial)
    swept = {a.key: ("--grid" if a.dist is None else "--sample") for a in
             (*spec.grid, *spec.sample)}

    def label(section: str, name: str) -> str:
        key = f"{section}.{name}"
        if key == "train.seed":
            return "--seeds"
        if key == "train.threads":
            return "--cpus-per-trial"
        if key == "env.reward_options":
            return "--grid reward.KEY"
        return f"{swept.get(key, '--grid')} {key}"

    return resolve([*spec.layers, Layer("flag", tree, label)])


def _check_reward_options(spec: SweepSpec, config: RunConfig) -> None:
    keys = [a.key.partition(".")[2] for a in spec.grid if a.key.startswith("reward.")]
    if not keys or not isinstance(config.env.reward, str):
        return
    _, options, kind = reward_info(config.env.reward)
    names = [o.name for o in options]
    bad = [k for k in keys if kind == "factory" and k not in names]
    if bad or (keys and kind == "plain"):
        valid = ", ".join(f"reward.{n}" for n in names) or "none"
        raise InputError(f"--grid reward.{(bad or keys)[0]}: not an option of reward "
                         f"{config.env.reward!r} (valid: {valid})")


def settings_of(spec: SweepSpec) -> list[dict[str, Any]]:
    """Every setting of a grid or random search, in order (seeded draws for random)."""
    combos = [dict(zip([a.key for a in spec.grid], values, strict=True))
              for values in itertools.product(*(a.values for a in spec.grid))]
    if spec.search == "grid":
        return combos
    out = []
    for i in range(spec.samples):
        for j, combo in enumerate(combos):
            rng = np.random.default_rng(derive_seed(0x5EE9, i, j))
            drawn = {}
            for a in spec.sample:
                if a.dist == "uniform":
                    drawn[a.key] = float(rng.uniform(a.low, a.high))
                elif a.dist == "loguniform":
                    drawn[a.key] = float(math.exp(rng.uniform(math.log(a.low),
                                                              math.log(a.high))))
                else:
                    drawn[a.key] = int(rng.integers(math.ceil(a.low), math.ceil(a.high)))
            out.append({**combo, **drawn})
    return out


def plan(spec: SweepSpec) -> list[Trial]:
    """Every trial, each configuration resolved and checked (InputError, one line), before
    anything runs. Optuna's settings are chosen as it goes: its bounds are checked."""
    trials = []
    if spec.search == "optuna":
        for axis in spec.sample:
            for bound in (axis.low, axis.high):
                value = int(bound) if field_type(axis.key) is int else bound
                trial_config(spec, {axis.key: value}, spec.seeds[0])
        for axis in spec.grid:
            for value in axis.values:
                trial_config(spec, {axis.key: value}, spec.seeds[0])
        _check_reward_options(spec, trial_config(spec, {}, spec.seeds[0]))
        return []
    for setting in settings_of(spec):
        for seed in spec.seeds:
            trials.append(Trial(trial_name(setting, seed), setting, seed,
                                trial_config(spec, setting, seed)))
    _check_reward_options(spec, trials[0].config)
    return trials


# ---------------------------------------------------------------- sweep.json


def spec_to_json(spec: SweepSpec) -> dict[str, Any]:
    return {"format": FORMAT_NAME, "format_version": FORMAT_VERSION,
            "layers": [{"kind": lay.kind, "values": lay.values} for lay in spec.layers],
            "seeds": list(spec.seeds),
            "grid": [{"key": a.key, "values": list(a.values)} for a in spec.grid],
            "sample": [{"key": a.key, "dist": a.dist, "low": a.low, "high": a.high}
                       for a in spec.sample],
            "samples": spec.samples, "search": spec.search, "metric": spec.metric,
            "cpus_per_trial": spec.cpus_per_trial, "success": spec.success}


def load_spec(sweep_dir: str | Path) -> SweepSpec:
    """The spec a sweep folder was started with (InputError when it is not one)."""
    p = Path(sweep_dir) / "sweep.json"
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
        if data.get("format") != FORMAT_NAME or data.get("format_version") != FORMAT_VERSION:
            raise ValueError("not a sweep of this Vinci")
        layers = tuple(Layer(d["kind"], d["values"],
                             lambda s, n, k=d["kind"]: f"[{s}] {n} ({k} value in {p})")
                       for d in data["layers"])
        grid = tuple(Axis(d["key"], tuple(tuple(v) if isinstance(v, list) else v
                                          for v in d["values"])) for d in data["grid"])
        sample = tuple(Axis(d["key"], (), d["dist"], float(d["low"]), float(d["high"]))
                       for d in data["sample"])
        return SweepSpec(layers, tuple(int(s) for s in data["seeds"]), grid, sample,
                         int(data["samples"]), data["search"], data["metric"],
                         int(data["cpus_per_trial"]), float(data["success"]))
    except FileNotFoundError:
        raise InputError(f"--resume {str(sweep_dir)!r}: no sweep.json (not a sweep)") from None
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise InputError(f"--resume {str(sweep_dir)!r}: unreadable sweep.json "
                         f"({one_line(exc)})") from None


# ---------------------------------------------------------------- one trial (a Ray worker)


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def trial_state(run_dir: Path, config: RunConfig) -> str:
    """``new``, ``done`` (a complete summary.json), ``resume`` (a checkpoint) or ``restart``
    (a run killed before its first checkpoint)."""
    if not run_dir.exists() or not folders.contents(run_dir):
        return "new"
    s = _read_json(run_dir / "summary.json")
    if s and not s.get("failed") and not s.get("interrupted") \
            and s.get("episodes") == config.train.episodes:
        return "done"
    if (run_dir / "checkpoint.json").is_file():
        return "resume"
    return "restart"


def _number(x: Any) -> float:
    return float(x) if isinstance(x, int | float) and x is not None else math.nan


def run_trial(spec: SweepSpec, trials_dir: Path, setting: Mapping[str, Any], seed: int,
              report: Callable[[dict[str, Any]], None]) -> dict[str, Any]:
    """Train one trial into ``trials_dir/NAME`` (or skip it when done), ``report``-ing each
    episode; the final result dict has ``status`` ``done`` or ``failed`` and ``error``."""
    name = trial_name(setting, seed)
    run_dir = trials_dir / name
    base = {"trial": name, "status": "running"}
    try:
        config = trial_config(spec, setting, seed)
        state = trial_state(run_dir, config)
        if state == "restart":
            if folders.kind_of(run_dir) != folders.TRAIN_RUN:
                raise InputError(f"{run_dir}: holds something other than a training run")
            shutil.rmtree(run_dir)
        if state != "done":

            def on_episode(st: trainer.EpisodeStats) -> None:
                report({**base, "episode": st.episode, "episodes": st.total_episodes,
                        "reward": st.final_reward, "best_reward": st.best_reward,
                        spec.metric: _number(st.best_eval_reward if spec.metric == "eval_reward"
                                             else None)})

            trainer.train(config, run_dir, on_episode, resume=state == "resume")
        s = _read_json(run_dir / "summary.json") or {}
        status = "done" if trial_state(run_dir, config) == "done" else "unfinished"
        out = {**base, "status": status, "error": "", "episode": s.get("episodes"),
               "reward": s.get("final_reward"), "best_reward": s.get("best_reward")}
    except Exception as exc:  # the trial fails, the sweep goes on
        why = str(exc) if isinstance(exc, VinciError) else describe_error(exc)
        out = {**base, "status": "failed", "error": one_line(why)}
        s = _read_json(run_dir / "summary.json") or {}
    for key in METRICS:
        out[key] = _number(s.get(key))
    return out


def _trainable(params: dict[str, Any], spec: SweepSpec, trials_dir: str,
               settings: list[dict[str, Any]]) -> None:
    """Ray Tune's function trainable: one trial, reported per episode."""
    from ray import tune  # the optional extra; only a Ray worker runs this

    setting, seed = _identify(spec, settings, params)
    final = run_trial(spec, Path(trials_dir), setting, seed, tune.report)
    tune.report(final)


def _identify(spec: SweepSpec, settings: list[dict[str, Any]],
              params: Mapping[str, Any]) -> tuple[dict[str, Any], int]:
    if "setting" in params:
        return settings[int(params["setting"])], int(params["seed"])
    keys = [a.key for a in (*spec.grid, *spec.sample)]
    setting = {k: params[k] for k in keys}
    for a in spec.sample:
        if field_type(a.key) is int:
            setting[a.key] = int(setting[a.key])
    return setting, spec.seeds[int(params.get("__trial_index__", 0))]


__all__ = ["METRICS", "SEARCHES", "Axis", "MissingDependencyError", "SweepSpec", "Trial",
           "load_spec", "parse_grid", "parse_sample", "parse_seeds", "plan", "require_ray",
           "run_trial", "spec_to_json", "trial_config", "trial_name"]
