"""`vinci pretrain`: train a Sketch-RNN on stroke data (npz, ndjson or Vinci's doodles)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from vinci_cli.cli.common import DeviceChoice, console, err_console, step_progress
from vinci_cli.errors import InputError

# CLI option → (dataclass, field); values of None keep the dataclass default.
_MODEL_OPTIONS = {
    "enc_size": "enc_rnn_size",
    "dec_size": "dec_rnn_size",
    "z_size": "z_size",
    "num_mixture": "num_mixture",
    "max_seq_len": "max_seq_len",
    "recurrent_dropout": "recurrent_dropout_keep_prob",
}
_TRAIN_OPTIONS = {
    "batch_size": "batch_size",
    "lr": "learning_rate",
    "lr_decay": "decay_rate",
    "min_lr": "min_learning_rate",
    "grad_clip": "grad_clip",
    "kl_weight": "kl_weight",
    "kl_weight_start": "kl_weight_start",
    "kl_decay_rate": "kl_decay_rate",
    "kl_tolerance": "kl_tolerance",
    "random_scale": "random_scale_factor",
    "stroke_drop": "augment_stroke_prob",
    "epochs": "epochs",
    "steps": "steps",
    "eval_every": "eval_every",
    "seed": "seed",
    "doodles": "doodles_train",
}


def _given(values: dict[str, Any], names: dict[str, str]) -> dict[str, Any]:
    return {field: values[opt] for opt, field in names.items() if values[opt] is not None}


def _progress_callback(progress: Any, task: Any):
    last_nll: list[float | None] = [None]

    def on_step(info: Any) -> None:
        nll = "-" if info.valid_nll is None else f"{info.valid_nll:.3f}"
        if not err_console.is_terminal and info.valid_nll != last_nll[0]:
            # No live bar in a log file: one line per validation instead.
            err_console.print(
                f"step {info.step}/{info.total_steps} loss {info.loss:.4f} "
                f"recon {info.recon:.4f} kl {info.kl:.4f} val NLL {nll}",
                markup=False,
            )
            last_nll[0] = info.valid_nll
        progress.update(
            task,
            completed=info.step,
            total=info.total_steps,
            loss=f"{info.loss:.3f}",
            nll=nll,
        )

    return on_step


def register(app: typer.Typer) -> None:
    @app.command("pretrain")
    def pretrain_cmd(
        out: Annotated[
            Path, typer.Option("--out", "-o", help="Run directory (model, checkpoints, curves).")
        ],
        data: Annotated[
            str | None,
            typer.Option(
                "--data", help="Training data: FILE.npz, FILE.ndjson, or 'shapes' (doodles)."
            ),
        ] = None,
        epochs: Annotated[int | None, typer.Option(help="Passes over the training set.")] = None,
        steps: Annotated[
            int | None, typer.Option(help="Train exactly this many steps (instead of epochs).")
        ] = None,
        device: Annotated[
            DeviceChoice, typer.Option(help="Where torch runs (auto: CUDA when present).")
        ] = DeviceChoice.auto,
        seed: Annotated[int | None, typer.Option(help="Seed: a CPU run repeats exactly.")] = None,
        enc_size: Annotated[int | None, typer.Option(help="Encoder LSTM units.")] = None,
        dec_size: Annotated[int | None, typer.Option(help="Decoder LSTM units.")] = None,
        z_size: Annotated[int | None, typer.Option(help="Latent vector size.")] = None,
        num_mixture: Annotated[int | None, typer.Option(help="Gaussians in the MDN.")] = None,
        max_seq_len: Annotated[
            int | None, typer.Option(help="Drop sketches longer than this many rows.")
        ] = None,
        recurrent_dropout: Annotated[
            float | None, typer.Option(help="Recurrent dropout keep probability (1 = off).")
        ] = None,
        unconditional: Annotated[
            bool, typer.Option("--unconditional", help="Decoder only (no encoder, no z).")
        ] = False,
        layer_norm: Annotated[
            bool, typer.Option("--layer-norm", help="Layer-normalised decoder LSTM.")
        ] = False,
        batch_size: Annotated[int | None, typer.Option(help="Sketches per batch.")] = None,
        lr: Annotated[float | None, typer.Option(help="Initial learning rate.")] = None,
        lr_decay: Annotated[
            float | None, typer.Option(help="Learning-rate decay per step.")
        ] = None,
        min_lr: Annotated[float | None, typer.Option(help="Learning-rate floor.")] = None,
        grad_clip: Annotated[float | None, typer.Option(help="Gradient clip value.")] = None,
        kl_weight: Annotated[float | None, typer.Option(help="Final KL weight.")] = None,
        kl_weight_start: Annotated[float | None, typer.Option(help="KL weight at step 0.")] = None,
        kl_decay_rate: Annotated[
            float | None, typer.Option(help="KL-weight annealing rate per step.")
        ] = None,
        kl_tolerance: Annotated[float | None, typer.Option(help="KL floor (KL_min).")] = None,
        random_scale: Annotated[
            float | None, typer.Option(help="Augmentation: random x/y scale ± this factor.")
        ] = None,
        stroke_drop: Annotated[
            float | None, typer.Option(help="Augmentation: point-drop probability.")
        ] = None,
        eval_every: Annotated[
            int | None, typer.Option(help="Also validate every N steps (always per epoch).")
        ] = None,
        doodles: Annotated[
            int | None, typer.Option(help="--data shapes: number of training doodles.")
        ] = None,
        float16: Annotated[
            bool, typer.Option("--float16", help="Store the model weights at half precision.")
        ] = False,
        resume: Annotated[
            bool, typer.Option("--resume", help="Continue the run in --out where it stopped.")
        ] = False,
    ) -> None:
        """Pre-train a Sketch-RNN (Ha & Eck 2017) and checkpoint it into --out."""
        from vinci_cli.device import resolve_device
        from vinci_cli.model import pretrain as engine
        from vinci_cli.model.sketch_rnn import SketchRNNConfig

        values = dict(locals())
        model_over = _given(values, _MODEL_OPTIONS)
        train_over = _given(values, _TRAIN_OPTIONS)
        if unconditional:
            model_over["conditional"] = False
        if layer_norm:
            model_over["layer_norm"] = True
        if float16:
            train_over["float16"] = True
        if epochs is not None and steps is not None:
            raise InputError("give --epochs or --steps, not both")
        dev = resolve_device(device.value)

        if resume:
            flags = {
                "data": data,
                **values,
                "unconditional": unconditional or None,
                "layer_norm": layer_norm or None,
                "float16": float16 or None,
            }
            fixed = [
                "--" + opt.replace("_", "-")
                for opt in (
                    "data",
                    *_MODEL_OPTIONS,
                    *_TRAIN_OPTIONS,
                    "unconditional",
                    "layer_norm",
                    "float16",
                )
                if opt not in ("epochs", "steps") and flags[opt] is not None
            ]
            if fixed:
                raise InputError(
                    f"--resume continues the settings saved in {out}; drop {', '.join(fixed)}"
                )
            run = engine.Pretrainer.resume(out, dev, epochs=epochs, steps=steps)
        else:
            if data is None:
                raise InputError("--data is required (FILE.npz, FILE.ndjson or 'shapes')")
            if (out / engine.TRAINER_FILE).exists():
                raise InputError(f"--out {out} already holds a run; use --resume or a new folder")
            try:
                cfg = engine.PretrainConfig(**train_over)
                model_cfg = SketchRNNConfig(**model_over)
            except ValueError as exc:
                raise InputError(str(exc)) from None
            if data == engine.SHAPES:
                err_console.print(
                    f"generating {cfg.doodles_train} training doodles …", markup=False
                )
            run = engine.Pretrainer(out, data, cfg, model_cfg, dev)

        c = run.model_config
        err_console.print(
            f"{len(run.prep.splits.train)} training / {len(run.prep.splits.valid)} validation "
            f"sketches ({run.prep.dropped} dropped as longer than the max length), "
            f"scale factor {c.scale_factor:.3f}, N_max {c.max_seq_len}; model enc {c.enc_rnn_size}"
            f" dec {c.dec_rnn_size} z {c.z_size} on {dev}",
            markup=False,
        )
        with step_progress("pretrain", "loss {task.fields[loss]}  val NLL {task.fields[nll]}",
                           tty_only=False) as progress:
            task = progress.add_task(
                "pretrain", total=run.total_steps, completed=run.step, loss="-", nll="-"
            )
            result = run.run(_progress_callback(progress, task))

        v = result.valid
        summary = (
            f"step {result.step}/{result.total_steps} in {result.wall_s:.0f} s; validation "
            f"recon {v.get('recon', float('nan')):.4f}, KL {v.get('kl', float('nan')):.4f}, "
            f"NLL/step {v.get('nll', float('nan')):.4f} (pixels); model in {result.out_dir}"
        )
        if result.interrupted:
            err_console.print(
                f"interrupted: checkpoint saved at {summary}; continue with "
                f"`vinci pretrain -o {out} --resume`",
                markup=False,
            )
            raise typer.Exit(130)
        console.print(summary, markup=False, soft_wrap=True)
