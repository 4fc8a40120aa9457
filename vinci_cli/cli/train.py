"""`vinci train` (DDPG on vinci/Sketch-v0) and `vinci evaluate` (a trained run's greedy actor)."""

from __future__ import annotations

import json
import math
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from vinci_cli import folders
from vinci_cli.cli.common import (
    DeviceChoice,
    console,
    err_console,
    field_help,
    is_tty,
    step_progress,
)
from vinci_cli.errors import InputError, one_line
from vinci_cli.rl import trainer
from vinci_cli.rl.config import TrainConfig, file_layer, flag_layer, load_run_config, resolve
from vinci_cli.rl.ddpg import DDPGConfig
from vinci_cli.rl.env import SketchEnvConfig
from vinci_cli.sketch.shapes import seed_shape_names


def parse_options(pairs: list[str] | None, flag: str = "--reward-opt") -> dict[str, str]:
    """``KEY=VALUE`` strings → dict (values stay strings; the reward converts them)."""
    out: dict[str, str] = {}
    for item in pairs or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise InputError(f"{flag} {item!r}: expected KEY=VALUE")
        out[key.strip()] = value
    return out


def _env_options(pairs: list[str]) -> dict[str, Any]:
    """``--env-opt`` values: JSON scalars where they parse (numbers, true/false), else text."""
    out: dict[str, Any] = {}
    for key, text in parse_options(pairs, "--env-opt").items():
        try:
            out[key] = json.loads(text)
        except ValueError:
            out[key] = text
    return out


TRUST_HELP = ("Let the run's config.json name its reward by module:attr or file.py:attr "
              "(code; a run folder is otherwise data and may only name a registered reward). "
              "Only for runs from a source you trust (docs/security.md).")


class CheckpointChoice(StrEnum):
    best = "best"
    last = "last"


def _progress() -> Any:
    # transient: an error or the summary line replaces it; a log file gets metrics.csv
    return step_progress("[bold]training", "latest {task.fields[latest]}  best {task.fields[best]}",
                         transient=True)


def _r(x: float | None) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:+.3f}"


def _seed_shapes(names: list[str] | None, battery: bool) -> tuple[str, ...] | None:
    """``--seed-shape`` values, then with ``--battery`` a blank page and the battery's
    figures as ``NAME@SIZE`` specs (written out, so config.json shows what was used)."""
    shapes = list(names or [])
    if battery:
        from vinci_cli.creativity.items import battery_starts

        shapes += battery_starts()
    return tuple(shapes) if shapes else None


def _shape_names() -> str:
    return ", ".join(seed_shape_names())


def register(app: typer.Typer) -> None:
    @app.command("train")
    def train(
        reward: Annotated[str | None, typer.Option(
            "--reward", help=field_help(SketchEnvConfig, "reward", "Reward: a registered name "
                                        "(vinci rewards list), module.path:attr or "
                                        "path/to/file.py:attr; its preset applies "
                                        "(vinci rewards show NAME)."))] = None,
        episodes: Annotated[int | None, typer.Option(
            "--episodes", min=1, help=field_help(TrainConfig, "episodes", "Episodes to train.",
                                                 True))] = None,
        seed: Annotated[int | None, typer.Option(
            "--seed", min=0, help=field_help(TrainConfig, "seed", "Master seed (a CPU run "
                                             "repeats exactly)."))] = None,
        run_dir: Annotated[Path | None, typer.Option(
            "--run-dir", help="Where the run is written [default: runs/train-REWARD-TIME].")
        ] = None,
        config_file: Annotated[Path | None, typer.Option(
            "--config", metavar="FILE", help="TOML file with [env], [ddpg] and [train] tables "
            "(over the reward's preset; flags win).")] = None,
        reward_opt: Annotated[list[str] | None, typer.Option(
            "--reward-opt", metavar="KEY=VALUE", help="Reward option (repeatable).")] = None,
        env_opt: Annotated[list[str] | None, typer.Option(
            "--env-opt", metavar="KEY=VALUE", help="Any [env] field (repeatable), e.g. "
            "snap=true, encoder=bidirectional (docs/environment.md).")] = None,
        seed_shape: Annotated[list[str] | None, typer.Option(
            "--seed-shape", metavar="NAME", help="Start episodes from this seed shape "
            f"(repeatable: round robin): {_shape_names()}.")] = None,
        battery: Annotated[bool, typer.Option(
            "--battery", help="Start episodes round robin from a blank page and every "
            "figure of the Torrance battery (Form B) at the size the test draws it (adds "
            "to --seed-shape).")] = False,
        prior_weight: Annotated[float | None, typer.Option(
            "--prior-weight", metavar="C", help=field_help(
                SketchEnvConfig, "prior_weight", "Add C · log p_prior(stroke | sketch so far) "
                "to every step's reward (Sequence Tutor's anchor; 0: off)."))] = None,
        prior: Annotated[str | None, typer.Option(
            "--prior", metavar="MODEL", help="The prior's drawer (default: the embedded "
            "drawer, the mixture of its classes; MODEL:CLASS for one class).")] = None,
        max_strokes: Annotated[int | None, typer.Option(
            "--max-strokes", min=1, help=field_help(SketchEnvConfig, "max_strokes",
                                                    "Strokes per episode."))] = None,
        max_offset: Annotated[float | None, typer.Option(
            "--max-offset", help=field_help(SketchEnvConfig, "max_offset",
                                            "Largest |dx|, |dy| of a stroke in pixels."))
        ] = None,
        device: Annotated[DeviceChoice | None, typer.Option(
            "--device", help=field_help(TrainConfig, "device", "Where the networks run."))
        ] = None,
        threads: Annotated[int | None, typer.Option(
            "--threads", min=1, help=field_help(TrainConfig, "threads", "torch CPU threads "
                                                "(none: every core; 1 per run when running "
                                                "several at once)."))] = None,
        actor_lr: Annotated[float | None, typer.Option(
            "--actor-lr", help=field_help(DDPGConfig, "actor_lr", "Actor Adam lr.", True))
        ] = None,
        critic_lr: Annotated[float | None, typer.Option(
            "--critic-lr", help=field_help(DDPGConfig, "critic_lr", "Critic Adam lr.", True))
        ] = None,
        tau: Annotated[float | None, typer.Option(
            "--tau", help=field_help(DDPGConfig, "tau", "Soft target update τ.", True))] = None,
        gamma: Annotated[float | None, typer.Option(
            "--gamma", help=field_help(DDPGConfig, "gamma", "Discount γ.", True))] = None,
        noise: Annotated[str | None, typer.Option(
            "--noise", help=field_help(DDPGConfig, "noise", "Exploration noise: ou or gaussian.",
                                       True))] = None,
        noise_sigma: Annotated[float | None, typer.Option(
            "--noise-sigma", help=field_help(DDPGConfig, "noise_sigma",
                                             "Noise σ in action units.", True))] = None,
        noise_offset_sigma: Annotated[float | None, typer.Option(
            "--noise-offset-sigma", help=field_help(
                DDPGConfig, "noise_offset_sigma", "σ of the offsets in action units "
                "(none: --noise-sigma).", True))] = None,
        noise_final_sigma: Annotated[float | None, typer.Option(
            "--noise-final-sigma", help=field_help(DDPGConfig, "noise_final_sigma",
                                                   "σ at the last episode (linear decay).",
                                                   True))] = None,
        offset_l2: Annotated[float | None, typer.Option(
            "--offset-l2", help=field_help(DDPGConfig, "offset_l2", "Pull of the actor's "
                                           "pre-tanh offsets towards zero.", True))] = None,
        batch_size: Annotated[int | None, typer.Option(
            "--batch-size", min=1, help=field_help(TrainConfig, "batch_size", "Minibatch.",
                                                   True))] = None,
        learning_starts: Annotated[int | None, typer.Option(
            "--learning-starts", min=0, help=field_help(TrainConfig, "learning_starts",
                                                        "Steps before the first update.", True))
        ] = None,
        train_freq: Annotated[int | None, typer.Option(
            "--train-freq", min=1, help=field_help(TrainConfig, "train_freq",
                                                   "Env steps between gradient phases.", True))
        ] = None,
        gradient_steps: Annotated[int | None, typer.Option(
            "--gradient-steps", min=1, help=field_help(TrainConfig, "gradient_steps",
                                                       "Gradient steps per phase.", True))
        ] = None,
        eval_every: Annotated[int | None, typer.Option(
            "--eval-every", min=1, help=field_help(TrainConfig, "eval_every", "Episodes "
                                                   "between greedy evaluations (the best is "
                                                   "kept).", True))] = None,
        actor_init: Annotated[str | None, typer.Option(
            "--actor-init", metavar="MODEL", help=field_help(
                TrainConfig, "actor_init", "Initialise the actor from a pretrained "
                "Sketch-RNN decoder.", True))] = None,
        resume: Annotated[Path | None, typer.Option(
            "--resume", metavar="DIR", help="Continue the run in DIR as configured "
            "(--episodes may raise its total).")] = None,
        trust_run: Annotated[bool, typer.Option(
            "--trust-run", help=TRUST_HELP)] = False,
    ) -> None:
        """Train a DDPG sketching agent on a reward (the paper's experiments)."""
        flags = {
            "env": dict(reward=reward, max_strokes=max_strokes, max_offset=max_offset,
                        prior_weight=prior_weight, prior=prior,
                        reward_options=parse_options(reward_opt) if reward_opt else None,
                        **(_env_options(env_opt) if env_opt else {})),
            "ddpg": dict(actor_lr=actor_lr, critic_lr=critic_lr, tau=tau, gamma=gamma,
                         noise=noise, noise_sigma=noise_sigma,
                         noise_offset_sigma=noise_offset_sigma,
                         noise_final_sigma=noise_final_sigma, offset_l2=offset_l2),
            "train": dict(episodes=episodes, seed=seed, batch_size=batch_size,
                          learning_starts=learning_starts, train_freq=train_freq,
                          gradient_steps=gradient_steps, eval_every=eval_every,
                          actor_init=actor_init, threads=threads,
                          device=device.value if device is not None else None,
                          seed_shapes=_seed_shapes(seed_shape, battery)),
        }
        notes: list[str] = []
        if trust_run and resume is None:
            raise InputError("--trust-run goes with --resume (a new run's --reward is "
                             "trusted as given)")
        if resume is not None:
            given = [k for s in flags.values() for k, v in s.items()
                     if v is not None and k not in ("episodes", "device")]
            given += [k for k, v in {"run_dir": run_dir, "config": config_file}.items()
                      if v is not None]
            if given:
                raise InputError(f"--resume continues a run as configured; drop "
                                 f"{', '.join('--' + k.replace('_', '-') for k in given)}")
            folders.check(resume, folders.TRAIN_RUN, resume=True, option="--resume")
            config = load_run_config(resume, notes, trust=trust_run)
            done = len(trainer.read_metrics(Path(resume) / "metrics.csv"))
            if episodes is not None and episodes < done:
                raise InputError(f"--episodes {episodes}: the run in {str(resume)!r} has "
                                 f"already trained {done} episodes; --resume never shrinks a "
                                 "run")
            for name, value in (("episodes", episodes),
                                ("device", flags["train"]["device"])):
                if value is not None:
                    config = config.replace("train", **{name: value})
            target: Path = resume
        else:
            layers = [file_layer(config_file, notes)] if config_file is not None else []
            config = resolve([*layers, flag_layer(flags)])
            target = run_dir or trainer.default_run_dir(config)
            folders.check(target, folders.TRAIN_RUN)  # before the environment is built
            done = 0
        for note in [*notes, *config.notes()]:
            err_console.print(f"note: {one_line(note)}", markup=False)
        if not is_tty():  # the bar is off in a log file; say where to follow the run
            console.print(f"training {config.train.episodes} episodes on "
                          f"{config.env.reward} into {target} (per episode: "
                          f"{target / 'metrics.csv'})", markup=False, soft_wrap=True)
        progress = _progress()
        task = progress.add_task("train", total=config.train.episodes, latest="-", best="-",
                                 completed=min(done, config.train.episodes))

        def on_episode(st: trainer.EpisodeStats) -> None:
            progress.update(task, completed=st.episode, latest=_r(st.final_reward),
                            best=_r(st.best_reward))

        with progress:  # transient: an error or the summary line below replaces it
            summary = trainer.train(config, target, on_episode, resume=resume is not None)
        if summary.interrupted:
            err_console.print(f"interrupted: checkpoint saved; continue with "
                              f"vinci train --resume {summary.run_dir}", markup=False)
            raise typer.Exit(130)
        took = f"{summary.session_wall_s:.1f} s"
        if resume is not None:
            took += f" (the run so far: {summary.wall_s:.1f} s)"
        console.print(
            f"trained {summary.episodes} episodes on {summary.reward} in {took}: "
            f"final {_r(summary.final_reward)}, best {_r(summary.best_reward)}, greedy eval "
            f"best {_r(summary.eval_reward)} (episode {summary.best_eval_episode}), last "
            f"{_r(summary.final_eval_reward)} → {summary.run_dir}", markup=False,
            soft_wrap=True)
        if summary.updates == 0:
            err_console.print(
                f"note: no gradient step was taken (updates start after "
                f"{config.train.learning_starts} steps): the agent is untrained and its "
                "picture means nothing", markup=False)

    @app.command("evaluate")
    def evaluate(
        run_dir: Annotated[Path, typer.Argument(help="A run directory written by vinci train.")],
        episodes: Annotated[int, typer.Option("--episodes", "-n", min=1,
                                              help="Greedy episodes to run.")] = 5,
        as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
        random: Annotated[bool, typer.Option(
            "--random", help="A uniform random policy instead (baseline).")] = False,
        seed: Annotated[int, typer.Option("--seed", min=0,
                                          help="Seed of the episode resets.")] = 0,
        output: Annotated[Path | None, typer.Option(
            "--output", "-o", help="Folder for the sketches (default RUN_DIR/eval).")] = None,
        device: Annotated[DeviceChoice, typer.Option("--device", help="Where the networks run.")
                          ] = DeviceChoice.cpu,
        checkpoint: Annotated[CheckpointChoice, typer.Option(
            "--checkpoint", help="best: the best greedy evaluation during training; last: "
            "the final networks.")] = CheckpointChoice.best,
        trust_run: Annotated[bool, typer.Option("--trust-run", help=TRUST_HELP)] = False,
    ) -> None:
        """Run a trained agent's greedy target actor and report its rewards."""
        agent = trainer.load_agent(run_dir, device=device.value, checkpoint=checkpoint.value,
                                   trust=trust_run)
        env = agent.make_env()
        out_dir = output or Path(run_dir) / "eval"
        results = []
        try:
            for i in range(episodes):
                ep_seed = seed + i
                if random:
                    policy = trainer.random_policy(env, np.random.default_rng(ep_seed))
                    res = trainer.run_episode(env, policy, ep_seed)
                else:
                    res = agent.episode(env, seed=ep_seed)
                results.append(res)
                stem = out_dir / f"{'random' if random else 'greedy'}-{i + 1:03d}"
                trainer.save_sketch(stem, res.strokes)
        finally:
            env.close()
        finals = np.array([r.final_reward for r in results])
        report = {
            "run_dir": str(run_dir), "policy": "random" if random else "greedy",
            "reward": trainer.reward_name(agent.config), "checkpoint": agent.checkpoint,
            "episodes": episodes,
            "mean": float(finals.mean()), "std": float(finals.std()),
            "min": float(finals.min()), "max": float(finals.max()),
            "mean_strokes": float(np.mean([r.steps for r in results])),
            "final_rewards": [float(x) for x in finals], "sketches": str(out_dir),
        }
        if as_json:
            typer.echo(json.dumps(report))
            return
        from rich.table import Table
        from rich.text import Text

        # the reward's name comes from the run folder: plain text, never markup
        table = Table(title=Text(f"{report['policy']} policy on {report['reward']} "
                                 f"({episodes} episodes)"))
        for col in ("mean", "std", "min", "max", "mean strokes"):
            table.add_column(col, justify="right")
        table.add_row(*(f"{report[k]:.3f}" for k in ("mean", "std", "min", "max")),
                      f"{report['mean_strokes']:.1f}")
        console.print(table)
        console.print(f"sketches in {out_dir}", markup=False)
