"""`vinci sweep`: seeds × settings of `vinci train` on Ray Tune (docs/sweep.md)."""

from __future__ import annotations

import math
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer

from vinci_cli.cli.common import console, err_console, field_help, is_tty
from vinci_cli.errors import InputError, one_line
from vinci_cli.rl.config import TrainConfig, file_layer, flag_layer
from vinci_cli.rl.env import SketchEnvConfig
from vinci_cli.rl.sweep import (
    SweepSpec,
    load_spec,
    parse_grid,
    parse_sample,
    parse_seeds,
    require_ray,
)
from vinci_cli.rl.sweep_run import SweepResult, TrialRow, run_sweep


class SearchChoice(StrEnum):
    grid = "grid"
    random = "random"
    optuna = "optuna"


class MetricChoice(StrEnum):
    eval_reward = "eval_reward"
    final_eval_reward = "final_eval_reward"
    final_reward = "final_reward"
    best_reward = "best_reward"


def _r(x: Any) -> str:
    return "-" if not isinstance(x, int | float) or not math.isfinite(x) else f"{x:+.3f}"


def trials_table(rows: list[TrialRow]) -> Any:
    """The live table: one line per trial."""
    from rich.table import Table
    from rich.text import Text

    table = Table(title="sweep", title_justify="left")
    for col in ("setting", "seed", "status", "episode", "reward", "best"):
        table.add_column(col, justify="right" if col not in ("setting", "status") else "left")
    for r in rows:
        table.add_row(Text(r.label), str(r.seed), r.status, f"{r.episode}/{r.total}",
                      _r(r.reward), _r(r.best_reward))
    return table


def _report(result: SweepResult, metric: str) -> None:
    from rich.table import Table
    from rich.text import Text

    table = Table(title=Text(f"trials by {metric}"), title_justify="left")
    for col in ("setting", "seed", "status", metric, "best", "error"):
        table.add_column(col)
    for r in result.rows:
        value = r.summary.get(metric) if r.status == "done" else None
        table.add_row(Text(r.label), str(r.seed), r.status, _r(value), _r(r.best_reward),
                      Text(one_line(r.error)[:80]))
    console.print(table)
    per = Table(title=Text(f"settings by mean {metric} over seeds"), title_justify="left")
    for col in ("setting", "mean", "std", "min", "max", "successes"):
        per.add_column(col)
    for s in result.settings:
        per.add_row(Text(s["setting"]), _r(s["mean"]), _r(s["std"]), _r(s["min"]),
                    _r(s["max"]), f"{s['successes']}/{s['seeds']}")
    console.print(per)


def register(app: typer.Typer) -> None:
    @app.command("sweep")
    def sweep(
        seeds: Annotated[str | None, typer.Option(
            "--seeds", metavar="SEEDS", help="Master seeds, a grid axis: 0-4 or 0,2,5 "
            "(required for a new sweep).")] = None,
        run_dir: Annotated[Path | None, typer.Option(
            "--run-dir", metavar="DIR", help="The sweep folder; each trial is a run "
            "directory under DIR/trials (required for a new sweep).")] = None,
        config_file: Annotated[Path | None, typer.Option(
            "--config", metavar="FILE", help="TOML file with [env], [ddpg] and [train] "
            "tables, as vinci train --config.")] = None,
        reward: Annotated[str | None, typer.Option(
            "--reward", help=field_help(SketchEnvConfig, "reward", "Reward of every trial "
                                        "(its preset applies)."))] = None,
        episodes: Annotated[int | None, typer.Option(
            "--episodes", min=1, help=field_help(TrainConfig, "episodes", "Episodes of "
                                                 "every trial (train.episodes).", True))
        ] = None,
        grid: Annotated[list[str] | None, typer.Option(
            "--grid", metavar="KEY=V1,V2", help="A grid axis over a field of the config "
            "tree (ddpg.tau, env.snap, train.batch_size, reward.KEY); repeatable.")] = None,
        sample: Annotated[list[str] | None, typer.Option(
            "--sample", metavar="KEY=DIST:LOW:HIGH", help="A sampled axis: uniform, "
            "loguniform or randint (e.g. ddpg.actor_lr=loguniform:1e-5:1e-3); "
            "repeatable; needs --search random or optuna.")] = None,
        samples: Annotated[int, typer.Option(
            "--samples", min=1, help="Draws of the sampled axes (random: per grid "
            "combination; optuna: its trials).")] = 1,
        search: Annotated[SearchChoice, typer.Option(
            "--search", help="grid: every combination; random: seeded draws; optuna: "
            "Optuna's sampler (the seeds repeat each of its settings).")] = SearchChoice.grid,
        metric: Annotated[MetricChoice, typer.Option(
            "--metric", help="Trial summary value the results are sorted by.")
        ] = MetricChoice.eval_reward,
        success: Annotated[float, typer.Option(
            "--success", help="A seed succeeds when its metric reaches this.")] = 0.9,
        cpus_per_trial: Annotated[int, typer.Option(
            "--cpus-per-trial", min=1, help="Ray CPUs of each trial and its torch threads "
            "(train.threads).")] = 1,
        address: Annotated[str | None, typer.Option(
            "--address", metavar="ADDR", help="Join this Ray cluster (ray start --head "
            "prints it) instead of starting Ray on this machine.")] = None,
        resume: Annotated[Path | None, typer.Option(
            "--resume", metavar="DIR", help="Finish the sweep in DIR: finished trials are "
            "kept, unfinished ones continue from their checkpoint.")] = None,
    ) -> None:
        """Train every setting × seed on Ray Tune and compare them (mean ± std over seeds)."""
        require_ray()
        if resume is not None:
            given = [name for name, value in (
                ("--seeds", seeds), ("--run-dir", run_dir), ("--config", config_file),
                ("--reward", reward), ("--episodes", episodes), ("--grid", grid),
                ("--sample", sample)) if value]
            given += [name for name, value, default in (
                ("--samples", samples, 1), ("--search", search, SearchChoice.grid),
                ("--metric", metric, MetricChoice.eval_reward), ("--success", success, 0.9),
                ("--cpus-per-trial", cpus_per_trial, 1)) if value != default]
            if given:
                raise InputError(f"--resume finishes a sweep as it was started; drop "
                                 f"{', '.join(given)}")
            spec = load_spec(resume)
            target: Path = resume
        else:
            if seeds is None:
                raise InputError("--seeds: required for a new sweep (e.g. --seeds 0-4)")
            if run_dir is None:
                raise InputError("--run-dir: required for a new sweep (the sweep folder)")
            notes: list[str] = []
            layers = [file_layer(config_file, notes)] if config_file is not None else []
            layers.append(flag_layer({"env": {"reward": reward}, "train": {"episodes": episodes}}))
            for note in notes:
                err_console.print(f"note: {one_line(note)}", markup=False)
            spec = SweepSpec(tuple(layers), parse_seeds(seeds),
                             tuple(parse_grid(g) for g in grid or []),
                             tuple(parse_sample(s) for s in sample or []), samples,
                             search.value, metric.value, cpus_per_trial, success)
            target = run_dir
        from rich.live import Live

        live = Live(console=err_console, transient=True, refresh_per_second=4,
                    auto_refresh=is_tty())

        def on_update(rows: list[TrialRow]) -> None:
            if is_tty():
                live.update(trials_table(rows))

        if is_tty():
            with live:
                result = run_sweep(spec, target, address=address, resume=resume is not None,
                                   on_update=on_update)
        else:
            result = run_sweep(spec, target, address=address, resume=resume is not None)
        _report(result, spec.metric)
        failed = sum(r.status == "failed" for r in result.rows)
        done = sum(r.status == "done" for r in result.rows)
        console.print(f"{done} of {len(result.rows)} trials done"
                      + (f", {failed} failed" if failed else "")
                      + f" in {result.wall_s:.1f} s → {result.sweep_dir}/results.csv, "
                      "summary.json, curves.png", markup=False, soft_wrap=True)
        if result.interrupted:
            err_console.print(f"interrupted: finished trials are kept; continue with "
                              f"vinci sweep --resume {result.sweep_dir}", markup=False)
            raise typer.Exit(130)
