"""``vinci finetune``: the drawer itself fine-tuned on a reward by policy gradient, anchored
to where it started (``vinci_cli/rl/finetune.py``, docs/creativity.md)."""

from __future__ import annotations

import shlex
import sys
import time
from pathlib import Path
from typing import Annotated

import typer

from vinci_cli.cli.common import console, field_help, step_progress
from vinci_cli.cli.train import _seed_shapes, parse_options
from vinci_cli.rl.finetune import FinetuneConfig


def register(app: typer.Typer) -> None:
    @app.command()
    def finetune(
        output: Annotated[Path, typer.Option(
            "--output", "-o", metavar="DIR", help="The new model folder (empty or new).")],
        reward: Annotated[str | None, typer.Option(
            "--reward", help=field_help(FinetuneConfig, "reward",
                                        "The reward each finished drawing is scored by."))
        ] = None,
        reward_opt: Annotated[list[str] | None, typer.Option(
            "--reward-opt", metavar="KEY=VALUE", help="Reward option (repeatable).")] = None,
        model: Annotated[str, typer.Option(
            "--model", help="The drawer to fine-tune (store name, folder or path).")
        ] = "default",
        steps: Annotated[int | None, typer.Option(
            "--steps", min=1, help=field_help(FinetuneConfig, "steps", "Updates."))] = None,
        batch: Annotated[int | None, typer.Option(
            "--batch", min=1, help=field_help(FinetuneConfig, "batch",
                                               "Drawings per update."))] = None,
        learning_rate: Annotated[float | None, typer.Option(
            "--learning-rate", help=field_help(FinetuneConfig, "learning_rate",
                                               "Adam's rate."))] = None,
        kl_weight: Annotated[float | None, typer.Option(
            "--kl-weight", help=field_help(FinetuneConfig, "kl_weight",
                                           "β of the KL anchor to the starting drawer."))
        ] = None,
        max_len: Annotated[int | None, typer.Option(
            "--max-len", min=1, help=field_help(FinetuneConfig, "max_len",
                                                "Most new rows per drawing."))] = None,
        seed_shape: Annotated[list[str] | None, typer.Option(
            "--seed-shape", metavar="NAME", help="Start drawings from this seed (NAME, "
            "NAME@SIZE or blank; repeatable, round robin).")] = None,
        battery: Annotated[bool, typer.Option(
            "--battery", help="Start drawings from a blank page and every Torrance battery "
            "figure (adds to --seed-shape).")] = False,
        eval_every: Annotated[int | None, typer.Option(
            "--eval-every", min=0, help=field_help(
                FinetuneConfig, "eval_every", "Evaluate every N updates and keep the best."))
        ] = None,
        eval_shape: Annotated[list[str] | None, typer.Option(
            "--eval-shape", metavar="NAME", help="A held-out evaluation start (repeatable; "
            "with --battery and none given: a blank page and Form A's figures).")] = None,
        temperature: Annotated[float | None, typer.Option(
            "--temperature", help=field_help(
                FinetuneConfig, "temperature",
                "τ the training drawings are sampled at (its tempered density is trained)."))
        ] = None,
        diversity_weight: Annotated[float | None, typer.Option(
            "--diversity-weight", help=field_help(
                FinetuneConfig, "diversity_weight",
                "w of the bonus for drawing a class the policy rarely draws."))] = None,
        diversity_per_start: Annotated[bool | None, typer.Option(
            "--diversity-per-start/--diversity-over-all", help=field_help(
                FinetuneConfig, "diversity_per_start",
                "Count the rarity bonus's classes per start, not over all drawings."))
        ] = None,
        learn: Annotated[str | None, typer.Option(
            "--learn", metavar="drawer|ideas", help=field_help(
                FinetuneConfig, "learn", "What learns: the drawer's weights, or its ideas "
                "(which class it draws from each start, the drawer frozen)."))] = None,
        ideas_learning_rate: Annotated[float | None, typer.Option(
            "--ideas-learning-rate", help=field_help(
                FinetuneConfig, "ideas_learning_rate", "Adam's rate on the idea policy."))
        ] = None,
        fit_sharpness: Annotated[float | None, typer.Option(
            "--fit-sharpness", help=field_help(
                FinetuneConfig, "fit_sharpness",
                "k of the idea policy's start and anchor, softmax(k * fit)."))] = None,
        guided: Annotated[bool | None, typer.Option(
            "--guided/--plain", help=field_help(
                FinetuneConfig, "guided", "Draw each class at the drawer's own class-guidance "
                "weight, as vinci draw does (with --learn ideas)."))] = None,
        candidates: Annotated[int | None, typer.Option(
            "--candidates", min=1, help=field_help(
                FinetuneConfig, "candidates",
                "K > 1: learn each start's best of K drawings (distilled generate and "
                "test) instead of REINFORCE."))] = None,
        config_file: Annotated[Path | None, typer.Option(
            "--config", metavar="FILE", help="TOML file with a [finetune] table of these "
            "settings (field names as in FinetuneConfig); options given here override it.")
        ] = None,
        seed: Annotated[int | None, typer.Option(
            "--seed", min=0, help="Seed of every draw. [default: 0]")] = None,
        threads: Annotated[int | None, typer.Option(
            "--threads", min=1, help="torch CPU threads (default: torch's).")] = None,
    ) -> None:
        """Fine-tune the drawer on a reward (REINFORCE with a KL anchor), or learn its ideas
        (--learn ideas); writes a model."""
        import dataclasses

        import torch

        from vinci_cli import folders
        from vinci_cli.model.store import load_model
        from vinci_cli.rl.finetune import finetune
        from vinci_cli.rl.ideas import learn_ideas

        folders.check(output, folders.MODEL, option="--output")
        given = {"reward": reward, "steps": steps, "batch": batch,
                 "learning_rate": learning_rate, "kl_weight": kl_weight, "max_len": max_len,
                 "seed": seed, "seed_shapes": _seed_shapes(seed_shape, battery),
                 "reward_options": parse_options(reward_opt) if reward_opt else None,
                 "eval_every": eval_every, "diversity_weight": diversity_weight,
                 "temperature": temperature, "candidates": candidates, "learn": learn,
                 "ideas_learning_rate": ideas_learning_rate,
                 "diversity_per_start": diversity_per_start, "fit_sharpness": fit_sharpness,
                 "guided": guided,
                 "eval_shapes": _eval_shapes(eval_shape, battery and bool(eval_every))}
        config = _config(config_file, {k: v for k, v in given.items() if v is not None})
        if threads is not None:
            torch.set_num_threads(threads)
        drawer = load_model(model)
        t0 = time.perf_counter()
        with step_progress("finetune", "reward {task.fields[reward]}  recognised "
                           "{task.fields[recognised]}", tty_only=False) as progress:
            task = progress.add_task("finetune", total=config.steps, reward="-",
                                     recognised="-")

            def on_step(step: int, st: dict[str, float]) -> None:
                progress.update(task, completed=step, reward=f"{st['reward']:+.3f}",
                                recognised=f"{st['recognised']:.0%}")
                if "eval" in st:
                    console.print(f"update {step}: held-out reward {st['eval']:+.4f}",
                                  markup=False)

            run = learn_ideas if config.learn == "ideas" else finetune
            tuned = run(drawer, config, on_step)
        took = time.perf_counter() - t0
        tuned.metadata = {**tuned.metadata, "name": output.name,
                          "finetuned_by": "vinci " + shlex.join(sys.argv[1:]),
                          "finetune": {k: v for k, v in dataclasses.asdict(config).items()
                                       if k != "reward_options"}, "finetune_s": round(took, 1)}
        tuned.save(output)
        folders.mark(output, folders.MODEL)
        chosen = tuned.metadata.get("finetune_selected")
        kept = (f"; kept update {chosen['step']} (held-out reward {chosen['eval_reward']:+.4f})"
                if chosen else "")
        console.print(f"fine-tuned {model} on {config.reward} in {took:.0f} s ({config.steps} "
                      f"updates × {config.batch} drawings{kept}) → {output}; draw with vinci "
                      f"draw --model {output}", markup=False)


def _config(path: Path | None, flags: dict[str, object]) -> FinetuneConfig:
    """The ``[finetune]`` table of ``--config`` (if given) with the options over it, built
    and checked as one :class:`FinetuneConfig`; a bad field is one InputError naming it and
    where it came from."""
    from vinci_cli.errors import InputError
    from vinci_cli.rl.config import build_section, read_toml

    values: dict[str, object] = {}
    if path is not None:
        data = read_toml(path)
        other = sorted(set(data) - {"finetune"})
        if other:
            raise InputError(f"--config {str(path)!r}: unknown table {other[0]!r} (vinci "
                             "finetune reads one [finetune] table)")
        table = data.get("finetune", {})
        if not isinstance(table, dict):
            raise InputError(f"--config {str(path)!r}: [finetune] must be a table")
        values = dict(table)
    values.update(flags)

    def label(name: str) -> str:
        if name in flags:
            return f"--{name.replace('_', '-')}"
        return f"[finetune] {name} in {path}" if path is not None else name

    return build_section(FinetuneConfig, "finetune", values, label)


def _eval_shapes(names: list[str] | None, battery: bool) -> tuple[str, ...] | None:
    """``--eval-shape`` values; with ``battery`` (``--battery --eval-every N``) and none
    given, the held-out form: a blank page and Form A's figures (training starts from
    Form B's)."""
    if names:
        return tuple(names)
    if battery:
        from vinci_cli.creativity.items import battery_starts

        return battery_starts("A")
    return None
