"""`vinci pretrain`: train a Sketch-RNN on stroke data (npz, ndjson or Vinci's doodles)."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Annotated, Any

import typer
from typer.core import TyperCommand

from vinci_cli import folders
from vinci_cli.cli.common import DeviceChoice, console, err_console, step_progress
from vinci_cli.errors import InputError

# Options named after SketchRNNConfig / PretrainConfig fields; None keeps the dataclass default.
_MODEL_FIELDS = (
    "enc_rnn_size",
    "dec_rnn_size",
    "z_size",
    "num_mixture",
    "max_seq_len",
    "recurrent_dropout_keep_prob",
    "class_size",
    "class_head_rank",
)
_TRAIN_FIELDS = (
    "batch_size",
    "learning_rate",
    "decay_rate",
    "min_learning_rate",
    "grad_value_clip",
    "kl_weight",
    "kl_weight_start",
    "kl_decay_rate",
    "kl_tolerance",
    "random_scale_factor",
    "augment_stroke_prob",
    "epochs",
    "steps",
    "eval_every",
    "seed",
    "doodles_train",
    "precision",
)
# Flags that set a bool field away from its default.
_SWITCHES = {"unconditional": ("conditional", False), "layer_norm": ("layer_norm", True)}


def _flag(field: str) -> str:
    """The option that sets ``field`` (``dec_rnn_size`` → ``--dec-rnn-size``)."""
    return "--" + ("unconditional" if field == "conditional" else field).replace("_", "-")


class _PretrainCommand(TyperCommand):
    """Shows each dataclass-owned default in the help, read from the dataclass itself."""

    def format_help(self, ctx: Any, formatter: Any) -> None:
        # Imported here, not at start-up: the configs live beside torch, which every other
        # command would then pay for; only `vinci pretrain --help` needs them.
        from dataclasses import fields

        from vinci_cli.model.pretrain_config import PretrainConfig
        from vinci_cli.model.sketch_rnn import SketchRNNConfig

        defaults = {f.name: f.default for cls in (SketchRNNConfig, PretrainConfig)
                    for f in fields(cls)}
        for param in self.params:
            value = defaults.get(param.name or "")
            help_text = getattr(param, "help", None) or ""
            # None (e.g. --steps: epochs decide) and on/off switches have no value to show.
            if value is None or isinstance(value, bool) or "default:" in help_text:
                continue
            shown = f"[default: {value}]"
            if self.rich_markup_mode is not None:  # rich would read the brackets as markup
                shown = "\\" + shown
            param.help = f"{help_text} {shown}"  # type: ignore[attr-defined]
        super().format_help(ctx, formatter)


def _progress_callback(progress: Any, task: Any):
    last_nll: list[float | None] = [None]

    def on_step(info: Any) -> None:
        nll = "—" if info.valid_nll is None else f"{info.valid_nll:.3f}"
        # No training loss before the first logged rows (log_every steps): a dash, not nan.
        loss = "—" if info.loss is None else f"{info.loss:.3f}"
        if not err_console.is_terminal and info.valid_nll != last_nll[0]:
            # No live bar in a log file: one line per validation instead.
            terms = (
                "" if info.loss is None
                else f" loss {info.loss:.4f} recon {info.recon:.4f} kl {info.kl:.4f}"
            )
            err_console.print(
                f"step {info.step}/{info.total_steps}{terms} val NLL {nll}", markup=False
            )
            last_nll[0] = info.valid_nll
        progress.update(task, completed=info.step, total=info.total_steps, loss=loss, nll=nll)

    return on_step


def _preparing(data: str, doodles: int, shapes: str) -> Any:
    """A live status line while the data are read or generated. In a log file only the slow
    case (generating doodles, minutes) gets its one line; a file's errors stay one line."""
    generating = data == shapes
    message = (
        f"generating {doodles} training doodles (--data {shapes}) …" if generating
        else f"reading {data} …"
    )
    if err_console.is_terminal:
        return err_console.status(message)
    if generating:
        err_console.print(message, markup=False)
    return contextlib.nullcontext()


def register(app: typer.Typer) -> None:
    @app.command("pretrain-data")
    def pretrain_data_cmd(
        out: Annotated[
            Path, typer.Option("--out", "-o", metavar="FILE.npz", help="The labelled set to write.")
        ],
        teachers: Annotated[
            Path | None,
            typer.Option("--teachers", metavar="DIR",
                         help="Folder of sketch-rnn-js CLASS.gen.json decoders (one class each)."),
        ] = None,
        drawer: Annotated[
            str | None,
            typer.Option("--drawer", metavar="MODEL",
                         help="Sample a class-conditional model's own classes instead of "
                         "--teachers (a store name, default, or a folder)."),
        ] = None,
        guidance: Annotated[
            float | None,
            typer.Option(help="With --drawer: class guidance weight for every class (0: "
                         "plain; default: the model's own weight per class)."),
        ] = None,
        per_class: Annotated[
            int, typer.Option(help="Training samples per class.")
        ] = 4000,
        valid_per_class: Annotated[
            int, typer.Option(help="Validation samples per class.")
        ] = 100,
        temperature: Annotated[
            float, typer.Option(help="Sampling temperature (1.0: the teachers' own distribution).")
        ] = 1.0,
        seed: Annotated[int, typer.Option(help="Seeds every class's samples.")] = 0,
        raw: Annotated[
            bool, typer.Option("--raw", help="Keep the teachers' own scale and points (default: "
                               "Quick, Draw! style, 255 px, RDP-simplified; docs/pretrain.md).")
        ] = False,
        device: Annotated[
            DeviceChoice, typer.Option(help="Where the teachers run.")
        ] = DeviceChoice.auto,
        only: Annotated[
            list[str] | None,
            typer.Option("--class", metavar="NAME",
                         help="Sample only this class (repeat for more); the set still names "
                         "every class, so it merges with a full set to weight these classes "
                         "more."),
        ] = None,
        keep_unfinished: Annotated[
            bool, typer.Option("--keep-unfinished",
                               help="Keep samples cut off at the model's max_seq_len rows "
                               "(default: draw them again, so every sample ended itself; "
                               "docs/pretrain.md).")
        ] = False,
    ) -> None:
        """Sample teacher decoders (or a class-conditional drawer's own classes) into a
        labelled set for distillation (vinci pretrain --data) or a recogniser."""
        from vinci_cli.device import resolve_device
        from vinci_cli.model import store
        from vinci_cli.model.classes import DEFAULT_GUIDANCE, class_guidance
        from vinci_cli.model.distill import drawer_samples, teacher_samples
        from vinci_cli.sketch.labelled import save_labelled

        if out.suffix.lower() != ".npz":
            raise InputError(f"--out {out}: the labelled set is written as a .npz file")
        if not (temperature > 0):
            raise InputError(f"--temperature must be > 0, got {temperature}")
        if (teachers is None) == (drawer is None):
            raise InputError("give exactly one of --teachers DIR and --drawer MODEL")
        if guidance is not None and (drawer is None or not (guidance >= 0)):
            raise InputError(f"--guidance {guidance}: a weight >= 0, with --drawer only")
        dev = resolve_device(device.value)
        with step_progress("classes", "{task.fields[name]}", tty_only=False) as progress:
            task = progress.add_task("classes", total=None, name="")

            def on_class(done: int, total: int, name: str) -> None:
                progress.update(task, completed=done, total=total, name=name)

            if drawer is not None:
                model = store.load_model(drawer, dev)
                n = len(model.config.classes)
                weights = ([guidance] * n if guidance is not None
                           else class_guidance(model, range(n), DEFAULT_GUIDANCE))
                data = drawer_samples(model, per_class, guidance=weights,
                                      valid_per_class=valid_per_class, temperature=temperature,
                                      seed=seed, raw=raw, only=only,
                                      keep_unfinished=keep_unfinished, on_class=on_class)
            else:
                assert teachers is not None
                data = teacher_samples(teachers, per_class, valid_per_class=valid_per_class,
                                       temperature=temperature, seed=seed, device=dev,
                                       raw=raw, only=only, keep_unfinished=keep_unfinished,
                                       on_class=on_class)
        save_labelled(out, data)
        console.print(
            f"{len(data.train.sketches)} training / {len(data.valid.sketches)} validation "
            f"samples of {len(data.classes)} classes in {out}", markup=False)

    @app.command("pretrain-latents")
    def pretrain_latents_cmd(
        model: Annotated[
            Path, typer.Option("--model", metavar="DIR", help="The trained VAE's model folder; "
                               "latents.safetensors is written into it.")
        ],
        data: Annotated[
            Path, typer.Option("--data", metavar="FILE.npz",
                               help="Labelled set whose drawings are encoded (vinci "
                               "pretrain-data).")
        ],
        per_class: Annotated[
            int, typer.Option(help="Drawings encoded per class (drawn at random).")
        ] = 256,
        split: Annotated[
            str, typer.Option(help="Split of --data to encode: train, valid or test.")
        ] = "train",
        seed: Annotated[int, typer.Option(help="Seeds which drawings are encoded.")] = 0,
    ) -> None:
        """Store the posterior means of drawings in a VAE's folder: blank-page drawings then
        decode one of them instead of a prior draw (docs/pretrain.md)."""
        import json

        from vinci_cli.fileio import write_json
        from vinci_cli.model.latents import LATENTS_FILE, fit_from_labelled, save_latents
        from vinci_cli.model.sketch_rnn import CONFIG_FILE, SketchRNN
        from vinci_cli.seeding import make_rng
        from vinci_cli.sketch.labelled import load_labelled

        if per_class < 1:
            raise InputError(f"--per-class must be at least 1, got {per_class}")
        if split not in ("train", "valid", "test"):
            raise InputError(f"--split must be train, valid or test, got {split!r}")
        vae = SketchRNN.load(model)
        if vae.encoder is None:
            raise InputError(f"--model {model}: a decoder-only model has no latent space")
        labelled = load_labelled(data)
        try:
            bank = fit_from_labelled(vae, labelled, per_class, make_rng(seed), split)
        except ValueError as exc:
            raise InputError(f"--data {data}: {exc}") from None
        # Only the bank and the config's note change: the weights stay byte for byte.
        save_latents(model, bank)
        doc = json.loads((model / CONFIG_FILE).read_text(encoding="utf-8"))
        doc.setdefault("metadata", {})["latents"] = {
            "data": data.name, "split": split, "per_class": per_class, "seed": seed,
            "codes": len(bank.codes)}
        write_json(model / CONFIG_FILE, doc)
        console.print(f"{len(bank.codes)} latent codes of {len(labelled.classes)} classes in "
                      f"{model / LATENTS_FILE}", markup=False)

    @app.command("pretrain", cls=_PretrainCommand)
    def pretrain_cmd(
        run_dir: Annotated[
            Path | None,
            typer.Option(
                "--run-dir",
                "--out",
                "-o",
                metavar="DIR",
                help="Run directory of a new run (model, checkpoints, curves).",
            ),
        ] = None,
        data: Annotated[
            list[str] | None,
            typer.Option(
                "--data",
                help="Training data: FILE.npz (a sketch-rnn set, or a labelled set from "
                "`vinci pretrain-data`: a class-conditional model), FILE.ndjson, or 'shapes'; "
                "repeat to merge labelled sets of the same classes.",
            ),
        ] = None,
        init: Annotated[
            str | None,
            typer.Option(
                "--init",
                metavar="MODEL",
                help="Train this model further (a model folder or name, e.g. 'default'): its "
                "shape, classes and scale factor, fresh optimiser; no shape options.",
            ),
        ] = None,
        epochs: Annotated[
            int | None, typer.Option(help="Passes over the training set.")
        ] = None,
        steps: Annotated[
            int | None, typer.Option(help="Train exactly this many steps (instead of epochs).")
        ] = None,
        device: Annotated[
            DeviceChoice, typer.Option(help="Where torch runs (auto: CUDA when present).")
        ] = DeviceChoice.auto,
        seed: Annotated[int | None, typer.Option(help="Seed: a CPU run repeats exactly.")] = None,
        enc_rnn_size: Annotated[
            int | None, typer.Option(help="Encoder LSTM units per direction.")
        ] = None,
        dec_rnn_size: Annotated[int | None, typer.Option(help="Decoder LSTM units.")] = None,
        z_size: Annotated[int | None, typer.Option(help="Latent vector size.")] = None,
        num_mixture: Annotated[int | None, typer.Option(help="Gaussians in the MDN.")] = None,
        max_seq_len: Annotated[
            int | None, typer.Option(help="Drop sketches longer than this many rows.")
        ] = None,
        recurrent_dropout_keep_prob: Annotated[
            float | None, typer.Option(help="Recurrent dropout keep probability (1 = off, and "
                                       "the fast fused LSTM in training).")
        ] = None,
        class_size: Annotated[
            int | None, typer.Option(help="Class embedding size (labelled data only).")
        ] = None,
        class_head_rank: Annotated[
            int | None, typer.Option(help="Rank of each class's own correction to the "
                                     "output layer (labelled data only; 0 = one shared head). "
                                     "Allowed with --init: adds heads that start at zero.")
        ] = None,
        unconditional: Annotated[
            bool, typer.Option("--unconditional", help="Decoder only (no encoder, no z).")
        ] = False,
        layer_norm: Annotated[
            bool, typer.Option("--layer-norm", help="Layer-normalised decoder LSTM.")
        ] = False,
        batch_size: Annotated[int | None, typer.Option(help="Sketches per batch.")] = None,
        learning_rate: Annotated[
            float | None, typer.Option(help="Adam's initial learning rate.")
        ] = None,
        decay_rate: Annotated[
            float | None, typer.Option(help="Learning-rate decay per step.")
        ] = None,
        min_learning_rate: Annotated[
            float | None, typer.Option(help="Learning-rate floor.")
        ] = None,
        grad_value_clip: Annotated[
            float | None, typer.Option(help="Clip every gradient element to ± this value.")
        ] = None,
        kl_weight: Annotated[float | None, typer.Option(help="Final KL weight.")] = None,
        kl_weight_start: Annotated[float | None, typer.Option(help="KL weight at step 0.")] = None,
        kl_decay_rate: Annotated[
            float | None, typer.Option(help="KL-weight annealing rate per step.")
        ] = None,
        kl_tolerance: Annotated[float | None, typer.Option(help="KL floor (KL_min).")] = None,
        random_scale_factor: Annotated[
            float | None, typer.Option(help="Augmentation: random x/y scale ± this factor.")
        ] = None,
        augment_stroke_prob: Annotated[
            float | None, typer.Option(help="Augmentation: point-drop probability.")
        ] = None,
        eval_every: Annotated[
            int | None, typer.Option(help="Also validate every N steps (always per epoch).")
        ] = None,
        doodles_train: Annotated[
            int | None, typer.Option(help="--data shapes: number of training doodles.")
        ] = None,
        float16: Annotated[
            bool, typer.Option("--float16", help="Store the model weights at half precision.")
        ] = False,
        freeze_encoder: Annotated[
            bool, typer.Option("--freeze-encoder",
                               help="Train the decoder only: the encoder, and every latent "
                               "code it gives, stays as --init left it.")
        ] = False,
        precision: Annotated[
            str | None,
            typer.Option(metavar="fp32|bf16",
                         help="Arithmetic of the training steps: fp32, or bf16 (matmuls and "
                              "the fused LSTM in bfloat16 under autocast, losses and weights "
                              "in fp32; a step 1.8x as fast on this project's AVX512-BF16 CPU)."),
        ] = None,
        resume: Annotated[
            Path | None,
            typer.Option(
                "--resume",
                metavar="DIR",
                help="Continue the run in DIR (--epochs or --steps may extend it).",
            ),
        ] = None,
    ) -> None:
        """Pre-train a Sketch-RNN (Ha & Eck 2017) and checkpoint it into --run-dir."""
        from vinci_cli.device import resolve_device
        from vinci_cli.model import pretrain as engine
        from vinci_cli.model.pretrain_config import PretrainConfig
        from vinci_cli.model.pretrain_data import SHAPES
        from vinci_cli.model.sketch_rnn import SketchRNNConfig

        data = list(data) if data else None  # typer gives an empty list for none
        values = dict(locals())
        model_over = {k: values[k] for k in _MODEL_FIELDS if values[k] is not None}
        train_over = {k: values[k] for k in _TRAIN_FIELDS if values[k] is not None}
        for flag, (field, value) in _SWITCHES.items():
            if values[flag]:
                model_over[field] = value
        if float16:
            train_over["float16"] = True
        if freeze_encoder:
            train_over["freeze_encoder"] = True
        if epochs is not None and steps is not None:
            raise InputError("give --epochs or --steps, not both")
        dev = resolve_device(device.value)

        if resume is not None:
            given = {"run_dir": run_dir, "data": data, "init": init, **model_over,
                     **train_over}
            fixed = [_flag(k) for k, v in given.items()
                     if v is not None and k not in ("epochs", "steps")]
            if fixed:
                raise InputError(
                    f"--resume continues the settings saved in {resume}; drop {', '.join(fixed)}"
                )
            folders.check(resume, folders.PRETRAIN_RUN, resume=True, option="--resume")
            saved_data, saved_cfg, _ = engine.load_settings(resume)
            engine.read_checkpoint(resume)  # a damaged or old checkpoint fails before the data
            with _preparing(engine.data_label(saved_data), saved_cfg.doodles_train, SHAPES):
                run = engine.Pretrainer.resume(resume, dev, epochs=epochs, steps=steps)
            target = resume
        else:
            if run_dir is None:
                raise InputError("--run-dir is required for a new run (or --resume DIR)")
            if not data:
                raise InputError("--data is required (FILE.npz, FILE.ndjson or 'shapes')")
            start = None
            if init is not None:
                shaped = [_flag(k) for k in model_over if k != "class_head_rank"]
                if shaped:
                    raise InputError(f"--init {init} brings its own shape; drop "
                                     f"{', '.join(shaped)}")
                from vinci_cli.model.store import load_model

                start = load_model(init)
            folders.check(run_dir, folders.PRETRAIN_RUN)  # before the data is loaded
            try:
                cfg = PretrainConfig(**train_over)
                model_cfg = SketchRNNConfig(**model_over)
            except ValueError as exc:
                raise InputError(str(exc)) from None
            spec = data[0] if len(data) == 1 else data
            with _preparing(engine.data_label(data), cfg.doodles_train, SHAPES):
                run = engine.Pretrainer(run_dir, spec, cfg, model_cfg, dev, init=start,
                                        init_source=init)
            target = run_dir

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
                "pretrain", total=run.total_steps, completed=run.step, loss="—", nll="—"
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
                f"`vinci pretrain --resume {target}`",
                markup=False,
            )
            raise typer.Exit(130)
        console.print(summary, markup=False, soft_wrap=True)
