"""`vinci train` (DDPG on vinci/Sketch-v0) and `vinci evaluate` (a trained run's greedy actor)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from vinci_cli.cli.common import DeviceChoice, console, err_console, step_progress
from vinci_cli.errors import InputError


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


def _progress() -> Any:
    # transient: an error or the summary line replaces it; a log file gets metrics.csv
    return step_progress("[bold]training", "latest {task.fields[latest]}  best {task.fields[best]}",
                         transient=True)


def _r(x: float | None) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:+.3f}"


def register(app: typer.Typer) -> None:
    @app.command("train")
    def train(
        reward: Annotated[str | None, typer.Option(
            "--reward", help="Reward: a registered name (vinci rewards list), "
            "module.path:attr or path/to/file.py:attr.")] = None,
        episodes: Annotated[int | None, typer.Option("--episodes", min=1,
                                                     help="Episodes to train.")] = None,
        seed: Annotated[int | None, typer.Option("--seed", help="Master seed (a CPU run "
                                                 "repeats exactly).")] = None,
        run_dir: Annotated[Path | None, typer.Option(
            "--run-dir", help="Where the run is written (default runs/train-REWARD-TIME).")] = None,
        config_file: Annotated[Path | None, typer.Option(
            "--config", help="TOML file of TrainConfig/DDPGConfig fields (CLI wins).")] = None,
        reward_opt: Annotated[list[str] | None, typer.Option(
            "--reward-opt", help="Reward option KEY=VALUE (repeatable).")] = None,
        env_opt: Annotated[list[str] | None, typer.Option(
            "--env-opt", help="Environment option KEY=VALUE (repeatable), e.g. "
            "end_action=pen, encoder=bidirectional (docs/environment.md).")] = None,
        seed_shape: Annotated[list[str] | None, typer.Option(
            "--seed-shape", help="Start episodes from this seed shape (repeatable: round "
            "robin), e.g. circle; vinci draw --help lists them.")] = None,
        max_strokes: Annotated[int | None, typer.Option("--max-strokes", min=1,
                                                        help="Strokes per episode.")] = None,
        max_offset: Annotated[float | None, typer.Option(
            "--max-offset", help="Largest |dx|, |dy| of a stroke in pixels.")] = None,
        device: Annotated[DeviceChoice | None, typer.Option("--device",
                                                            help="auto, cpu or cuda.")] = None,
        actor_lr: Annotated[float | None, typer.Option("--actor-lr", help="Actor Adam lr.")] = None,
        critic_lr: Annotated[float | None, typer.Option("--critic-lr",
                                                        help="Critic Adam lr.")] = None,
        batch_size: Annotated[int | None, typer.Option("--batch-size", help="Minibatch.")] = None,
        tau: Annotated[float | None, typer.Option("--tau", help="Soft target update τ.")] = None,
        gamma: Annotated[float | None, typer.Option("--gamma", help="Discount γ.")] = None,
        noise: Annotated[str | None, typer.Option(
            "--noise", help="Exploration noise: ou or gaussian.")] = None,
        noise_sigma: Annotated[float | None, typer.Option(
            "--noise-sigma", help="Noise σ in action units.")] = None,
        noise_final_sigma: Annotated[float | None, typer.Option(
            "--noise-final-sigma", help="σ at the last episode (linear decay).")] = None,
        learning_starts: Annotated[int | None, typer.Option(
            "--learning-starts", help="Steps before the first update.")] = None,
        train_freq: Annotated[int | None, typer.Option(
            "--train-freq", help="Env steps between gradient phases.")] = None,
        gradient_steps: Annotated[int | None, typer.Option(
            "--gradient-steps", help="Gradient steps per phase.")] = None,
        actor_init: Annotated[str | None, typer.Option(
            "--actor-init", metavar="MODEL",
            help="Initialise the actor from a pretrained Sketch-RNN decoder.")] = None,
        resume: Annotated[Path | None, typer.Option(
            "--resume", metavar="DIR", help="Continue the run in DIR (--episodes may raise "
            "its total).")] = None,
    ) -> None:
        """Train a DDPG sketching agent on a reward (the paper's experiments)."""
        from vinci_cli.rl import trainer

        ddpg_opts = dict(actor_lr=actor_lr, critic_lr=critic_lr, batch_size=batch_size, tau=tau,
                         gamma=gamma, noise=noise, noise_sigma=noise_sigma,
                         noise_final_sigma=noise_final_sigma, learning_starts=learning_starts,
                         train_freq=train_freq, gradient_steps=gradient_steps,
                         actor_init=actor_init)
        train_opts: dict[str, Any] = dict(
            reward=reward, episodes=episodes, seed=seed, max_strokes=max_strokes,
            max_offset=max_offset, device=device.value if device is not None else None,
            reward_options=parse_options(reward_opt) if reward_opt else None,
            env_options=_env_options(env_opt) if env_opt else None,
            seed_shapes=tuple(seed_shape) if seed_shape else None)
        if resume is not None:
            extra = [k for k, v in {**ddpg_opts, **train_opts, "run_dir": run_dir,
                                    "config": config_file}.items()
                     if v is not None and k not in ("episodes", "device")]
            if extra:
                raise InputError(f"--resume continues a run as configured; drop "
                                 f"{', '.join('--' + k.replace('_', '-') for k in extra)}")
            base = trainer.load_run_config(resume)
            config = trainer.merge_config(base, {"episodes": episodes,
                                                 "device": train_opts["device"]}, {})
            target = resume
        else:
            base = (trainer.load_toml_config(config_file) if config_file is not None
                    else trainer.TrainConfig())
            config = trainer.merge_config(base, train_opts, ddpg_opts)
            target = run_dir or trainer.default_run_dir(config)
        progress = _progress()
        done = len(trainer.read_metrics(Path(resume) / "metrics.csv")) if resume else 0
        task = progress.add_task("train", total=config.episodes, latest="-", best="-",
                                 completed=min(done, config.episodes))

        def on_episode(st: trainer.EpisodeStats) -> None:
            progress.update(task, completed=st.episode, latest=_r(st.final_reward),
                            best=_r(st.best_reward))

        with progress:  # transient: an error or the summary line below replaces it
            summary = trainer.train(config, target, on_episode, resume=resume is not None)
        if summary.interrupted:
            err_console.print(f"interrupted: checkpoint saved; continue with "
                              f"vinci train --resume {summary.run_dir}", markup=False)
            raise typer.Exit(130)
        console.print(
            f"trained {summary.episodes} episodes on {summary.reward} in {summary.wall_s:.1f} s: "
            f"final {_r(summary.final_reward)}, best {_r(summary.best_reward)}, "
            f"greedy eval {_r(summary.eval_reward)} → {summary.run_dir}", markup=False)

    @app.command("evaluate")
    def evaluate(
        run_dir: Annotated[Path, typer.Argument(help="A run directory written by vinci train.")],
        episodes: Annotated[int, typer.Option("--episodes", "-n", min=1,
                                              help="Greedy episodes to run.")] = 5,
        as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
        random: Annotated[bool, typer.Option(
            "--random", help="A uniform random policy instead (baseline).")] = False,
        seed: Annotated[int, typer.Option("--seed", help="Seed of the episode resets.")] = 0,
        output: Annotated[Path | None, typer.Option(
            "--output", "-o", help="Folder for the sketches (default RUN_DIR/eval).")] = None,
        device: Annotated[DeviceChoice, typer.Option("--device", help="auto, cpu or cuda.")
                          ] = DeviceChoice.cpu,
    ) -> None:
        """Run a trained agent's greedy target actor and report its rewards."""
        from vinci_cli.rl import trainer

        agent = trainer.load_agent(run_dir, device=device.value)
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
            "reward": agent.config.reward, "episodes": episodes,
            "mean": float(finals.mean()), "std": float(finals.std()),
            "min": float(finals.min()), "max": float(finals.max()),
            "mean_strokes": float(np.mean([r.steps for r in results])),
            "final_rewards": [float(x) for x in finals], "sketches": str(out_dir),
        }
        if as_json:
            typer.echo(json.dumps(report))
            return
        from rich.table import Table

        table = Table(title=f"{report['policy']} policy on {report['reward']} "
                      f"({episodes} episodes)")
        for col in ("mean", "std", "min", "max", "mean strokes"):
            table.add_column(col, justify="right")
        table.add_row(*(f"{report[k]:.3f}" for k in ("mean", "std", "min", "max")),
                      f"{report['mean_strokes']:.1f}")
        console.print(table)
        console.print(f"sketches in {out_dir}", markup=False)
