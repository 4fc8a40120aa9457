"""Running a sweep on Ray Tune and writing its results (the spec: :mod:`vinci_cli.rl.sweep`).

:func:`run_sweep` claims the sweep folder (kind ``sweep``, locked while it runs), starts
Ray in-process for the machine's CPUs (its temp files in a temp folder, removed after) or
joins a cluster (``address``), and hands the trials to Ray Tune's ``Tuner``. A Tune
callback keeps one :class:`TrialRow` per trial for the live table. At the end (also after
Ctrl-C) it writes ``results.csv``, ``summary.json`` and ``curves.png`` from the trials'
run directories, so they always describe what is on disk.
"""

from __future__ import annotations

import csv
import io
import logging
import math
import os
import shutil
import signal
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vinci_cli import fileio, folders
from vinci_cli.rl import trainer
from vinci_cli.rl.sweep import (
    FORMAT_NAME,
    METRICS,
    SweepSpec,
    _identify,
    _read_json,
    _trainable,
    plan,
    require_ray,
    setting_label,
    settings_of,
    spec_to_json,
    trial_config,
    trial_name,
)
from vinci_cli.seeding import derive_seed

RESULT_COLUMNS = ("trial", "setting", "seed", "status", *METRICS, "episodes",
                  "episodes_to_threshold", "wall_s", "error")
"""results.csv: one row per trial, best ``metric`` first."""
# Ray's own console output and loggers: the sweep shows its own table and writes its files
_RAY_ENV = {"RAY_AIR_NEW_OUTPUT": "0", "TUNE_DISABLE_AUTO_CALLBACK_LOGGERS": "1",
            "RAY_CHDIR_TO_TRIAL_DIR": "0", "TUNE_DISABLE_STRICT_METRIC_CHECKING": "1",
            "RAY_DEDUP_LOGS": "0", "TUNE_MAX_PENDING_TRIALS_PG": "4"}


@dataclass
class TrialRow:
    """What the live table and results.csv show of one trial."""

    name: str
    setting: dict[str, Any]
    seed: int
    total: int
    """Episodes the trial trains."""
    status: str = "pending"
    """pending, running, done, failed or unfinished."""
    episode: int = 0
    reward: float | None = None
    best_reward: float | None = None
    error: str = ""
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def label(self) -> str:
        return setting_label(self.setting)


@dataclass
class SweepResult:
    """What :func:`run_sweep` returns (summary.json holds the same)."""

    sweep_dir: Path
    rows: list[TrialRow]
    """Sorted by the metric, best first; trials without a value last."""
    settings: list[dict[str, Any]]
    """Per setting: label, mean, std, min, max over finished seeds, successes."""
    interrupted: bool
    wall_s: float


def _load_index(sweep_dir: Path) -> dict[str, dict[str, Any]]:
    data = _read_json(sweep_dir / "trials.json") or {}
    return {k: v for k, v in data.items() if isinstance(v, dict)}


def run_sweep(spec: SweepSpec, sweep_dir: str | Path, *, address: str | None = None,
              resume: bool = False,
              on_update: Callable[[list[TrialRow]], None] | None = None) -> SweepResult:
    """Run (or ``resume``) the sweep into ``sweep_dir``; ``on_update`` gets the trial rows
    whenever one changes. Ctrl-C returns with ``interrupted=True`` after writing results."""
    require_ray()
    trials = plan(spec)  # every configuration is checked before the folder is touched
    sweep_dir = Path(sweep_dir).absolute()
    option = "--resume" if resume else "--run-dir"
    with folders.writing(sweep_dir, folders.SWEEP, resume=resume, option=option):
        if not resume:
            fileio.write_json(sweep_dir / "sweep.json", spec_to_json(spec))
        (sweep_dir / "trials").mkdir(exist_ok=True)
        index = _load_index(sweep_dir)
        for t in trials:
            index.setdefault(t.name, {"setting": t.setting, "seed": t.seed})
        fileio.write_json(sweep_dir / "trials.json", index)
        rows = {name: _row(spec, entry["setting"], int(entry["seed"]))
                for name, entry in index.items()}
        for r in rows.values():
            _refresh(sweep_dir, r)
            if resume:
                _wait_unlocked(sweep_dir / "trials" / r.name)
        t0 = time.perf_counter()
        interrupted = _tune(spec, sweep_dir, rows, index, address, on_update)
        return _finish(spec, sweep_dir, rows, interrupted, time.perf_counter() - t0)


def _wait_unlocked(run_dir: Path, timeout: float = 30.0) -> None:
    """Wait while a trial of the interrupted session (a Ray worker still exiting) holds the
    trial's lock; FolderInUseError after ``timeout`` seconds."""
    if not run_dir.is_dir():
        return
    deadline = time.monotonic() + timeout
    while True:
        try:
            with folders.lock(run_dir, option="--resume"):
                return
        except folders.FolderInUseError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)


def _row(spec: SweepSpec, setting: dict[str, Any], seed: int) -> TrialRow:
    setting = {k: tuple(v) if isinstance(v, list) else v for k, v in setting.items()}
    total = trial_config(spec, setting, seed).train.episodes
    return TrialRow(trial_name(setting, seed), setting, seed, total)


def _complete(summary: dict[str, Any] | None, total: int) -> bool:
    return bool(summary) and not summary.get("failed") and not summary.get("interrupted") \
        and summary.get("episodes") == total


def _refresh(sweep_dir: Path, r: TrialRow) -> None:
    """The row's status and values from its run directory."""
    s = _read_json(sweep_dir / "trials" / r.name / "summary.json")
    r.summary = s or {}
    if _complete(s, r.total):
        r.status, r.error = "done", ""
    elif r.status in ("running", "done") or (s and r.status != "failed"):
        r.status = "unfinished"
    if s:
        r.episode = int(s.get("episodes") or 0)
        r.reward, r.best_reward = s.get("final_reward"), s.get("best_reward")


def _space(tune: Any, spec: SweepSpec) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for a in spec.sample:
        if a.dist == "uniform":
            out[a.key] = tune.uniform(a.low, a.high)
        elif a.dist == "loguniform":
            out[a.key] = tune.loguniform(a.low, a.high)
        else:
            out[a.key] = tune.randint(math.ceil(a.low), math.ceil(a.high))
    for a in spec.grid:  # Optuna cannot walk a grid: the values become a choice
        out[a.key] = tune.choice(list(a.values))
    return out


def _tune(spec: SweepSpec, sweep_dir: Path, rows: dict[str, TrialRow],
          index: dict[str, dict[str, Any]], address: str | None,
          on_update: Callable[[list[TrialRow]], None] | None) -> bool:
    for key, value in _RAY_ENV.items():
        os.environ.setdefault(key, value)
    # Ray Tune is the optional extra vinci[sweep] (require_ray checked it): imported here
    import ray
    from ray import tune

    temp = Path(tempfile.mkdtemp(prefix="vinci-ray-"))
    started = False
    try:
        if not ray.is_initialized():
            kwargs: dict[str, Any] = dict(include_dashboard=False, log_to_driver=False,
                                          logging_level=logging.ERROR)
            if address:
                ray.init(address=address, **kwargs)
            else:  # the workers import the Vinci this process runs, not another install
                here = str(Path(__file__).resolve().parents[2])
                path = os.pathsep.join(p for p in (here, os.environ.get("PYTHONPATH")) if p)
                ray.init(num_cpus=os.cpu_count() or 1, _temp_dir=str(temp / "ray"),
                         runtime_env={"env_vars": {"PYTHONPATH": path}}, **kwargs)
            started = True
        settings = settings_of(spec) if spec.search != "optuna" else []
        trainable = tune.with_resources(
            tune.with_parameters(_trainable, spec=spec, trials_dir=str(sweep_dir / "trials"),
                                 settings=settings), {"cpu": spec.cpus_per_trial})
        if spec.search == "optuna":
            from ray.tune.search import Repeater
            from ray.tune.search.optuna import OptunaSearch

            searcher = Repeater(OptunaSearch(metric=spec.metric, mode="max",
                                             seed=derive_seed(0x0E7A, len(spec.seeds)) % 2**32),
                                repeat=len(spec.seeds), set_index=True)
            space = _space(tune, spec)
            config = tune.TuneConfig(search_alg=searcher,
                                     num_samples=spec.samples * len(spec.seeds))
        else:
            space = {"setting": tune.grid_search(list(range(len(settings)))),
                     "seed": tune.grid_search(list(spec.seeds))}
            config = tune.TuneConfig(num_samples=1)
        callback = _callback(tune, spec, settings, sweep_dir, rows, index, on_update)
        run = tune.RunConfig(name="sweep", storage_path=str(temp / "tune"), verbose=0,
                             callbacks=[callback],
                             failure_config=tune.FailureConfig(max_failures=0))
        tuner = tune.Tuner(trainable, param_space=space, tune_config=config, run_config=run)
        # Tune turns the first Ctrl-C into a graceful stop and restores the handler only
        # then; an interrupt that bypasses it would leave its handler installed
        handler = signal.getsignal(signal.SIGINT)
        try:
            tuner.fit()
        except KeyboardInterrupt:
            return True
        finally:
            if threading.current_thread() is threading.main_thread():
                signal.signal(signal.SIGINT, handler)
        return False
    finally:
        if started:
            ray.shutdown()
        shutil.rmtree(temp, ignore_errors=True)


def _callback(tune: Any, spec: SweepSpec, settings: list[dict[str, Any]], sweep_dir: Path,
              rows: dict[str, TrialRow], index: dict[str, dict[str, Any]],
              on_update: Callable[[list[TrialRow]], None] | None) -> Any:
    def notify() -> None:
        if on_update is not None:
            on_update(list(rows.values()))

    class Progress(tune.Callback):  # type: ignore[misc, name-defined]
        """Tune's trial events → the rows of the live table (and trials.json)."""

        def _row(self, trial: Any) -> TrialRow:
            setting, seed = _identify(spec, settings, trial.config)
            name = trial_name(setting, seed)
            if name not in rows:
                rows[name] = _row(spec, setting, seed)
            if name not in index:
                index[name] = {"setting": setting, "seed": seed}
                fileio.write_json(sweep_dir / "trials.json", index)
            return rows[name]

        def on_trial_start(self, iteration: int, trials: Any, trial: Any, **info: Any) -> None:
            r = self._row(trial)
            if r.status != "done":
                r.status = "running"
            notify()

        def on_trial_result(self, iteration: int, trials: Any, trial: Any,
                            result: dict[str, Any], **info: Any) -> None:
            r = self._row(trial)
            r.status = str(result.get("status", "running"))
            r.episode = int(result.get("episode") or r.episode)
            r.reward = result.get("reward", r.reward)
            r.best_reward = result.get("best_reward", r.best_reward)
            r.error = str(result.get("error") or "")
            notify()

        def on_trial_error(self, iteration: int, trials: Any, trial: Any,
                           **info: Any) -> None:
            r = self._row(trial)
            r.status = "failed"
            r.error = r.error or "the trial's process failed (Ray's log has the traceback)"
            notify()

    return Progress()


# ---------------------------------------------------------------- results


def _value(r: TrialRow, key: str) -> float:
    v = r.summary.get(key) if r.status == "done" else None
    return float(v) if isinstance(v, int | float) and math.isfinite(v) else math.nan


def _finish(spec: SweepSpec, sweep_dir: Path, rows: dict[str, TrialRow], interrupted: bool,
            wall: float) -> SweepResult:
    for r in rows.values():
        _refresh(sweep_dir, r)
        if interrupted and r.status == "running":
            r.status = "unfinished"
    ordered = sorted(rows.values(), key=lambda r: (math.isnan(_value(r, spec.metric)),
                                                   -np.nan_to_num(_value(r, spec.metric)),
                                                   r.label, r.seed))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(RESULT_COLUMNS)
    for r in ordered:
        s = r.summary if r.status == "done" else {}
        w.writerow([r.name, r.label, r.seed, r.status,
                    *("" if math.isnan(_value(r, k)) else f"{_value(r, k):.6g}" for k in METRICS),
                    s.get("episodes", r.episode), s.get("episodes_to_threshold") or "",
                    s.get("wall_s", ""), r.error])
    fileio.write_bytes(sweep_dir / "results.csv", buf.getvalue().encode("utf-8"))
    groups: dict[str, list[TrialRow]] = {}
    for r in sorted(rows.values(), key=lambda r: (r.label, r.seed)):
        groups.setdefault(r.label, []).append(r)
    settings = []
    for label, members in groups.items():
        values = [v for v in (_value(r, spec.metric) for r in members) if not math.isnan(v)]
        stats = ({"mean": float(np.mean(values)), "std": float(np.std(values)),
                  "min": float(np.min(values)), "max": float(np.max(values))} if values
                 else {"mean": None, "std": None, "min": None, "max": None})
        settings.append({"setting": label, "values": members[0].setting, "seeds": len(members),
                         "finished": len(values), **stats,
                         "successes": sum(v >= spec.success for v in values),
                         "failed": sum(r.status == "failed" for r in members),
                         "trials": [r.name for r in members]})
    settings.sort(key=lambda s: (s["mean"] is None, -(s["mean"] or 0.0)))
    interrupted = interrupted or any(r.status in ("pending", "running", "unfinished")
                                     for r in rows.values())
    fileio.write_json(sweep_dir / "summary.json", {
        "format": FORMAT_NAME, "metric": spec.metric, "success": spec.success,
        "trials": len(rows), "done": sum(r.status == "done" for r in rows.values()),
        "failed": sum(r.status == "failed" for r in rows.values()),
        "interrupted": interrupted, "wall_s": round(wall, 3), "settings": settings})
    plot_curves(sweep_dir / "curves.png", sweep_dir, groups)
    return SweepResult(sweep_dir, ordered, settings, interrupted, wall)


def plot_curves(path: Path, sweep_dir: Path, groups: dict[str, list[TrialRow]]) -> None:
    """Final reward against episodes per setting: the mean over finished seeds and a ± std
    band (as figure 8b of the paper)."""
    # matplotlib is heavy (0.5 s to import); only a finished sweep needs it
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.6), dpi=100)
    for label, members in groups.items():
        curves = []
        for r in members:
            if r.status != "done":
                continue
            rows = trainer.read_metrics(sweep_dir / "trials" / r.name / "metrics.csv")
            curves.append([float(x["final_reward"]) for x in rows if x.get("final_reward")])
        n = min((len(c) for c in curves), default=0)
        if n == 0:
            continue
        a = np.array([c[:n] for c in curves])
        mean, std = a.mean(axis=0), a.std(axis=0)
        x = np.arange(1, n + 1)
        (line,) = ax.plot(x, mean, lw=1.3, label=f"{label} ({len(curves)} seeds)")
        ax.fill_between(x, mean - std, mean + std, color=line.get_color(), alpha=0.2)
    ax.set_xlabel("episode")
    ax.set_ylabel("final reward")
    ax.grid(alpha=0.3)
    if ax.lines:
        ax.legend(fontsize=7)
    ax.set_title("reward per episode, mean ± std over seeds", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    fileio.write_bytes(path, buf.getvalue())


__all__ = ["RESULT_COLUMNS", "SweepResult", "TrialRow", "plot_curves", "run_sweep"]
