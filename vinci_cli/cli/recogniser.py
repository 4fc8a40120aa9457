"""`vinci recogniser train` and `combine`: make the recogniser of `vinci classify`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from vinci_cli.cli.common import DeviceChoice, err_console, step_progress

recogniser_app = typer.Typer(
    rich_markup_mode=None,
    help="The recogniser of `vinci classify` (docs/recogniser.md).",
    no_args_is_help=True,
)


def _callback(progress: Any, task: Any):
    def on_progress(info: Any) -> None:
        done = (info.epoch - 1) * info.batches + info.batch
        progress.update(task, completed=done, total=info.epochs * info.batches,
                        loss=f"{info.loss:.3f}")
        if info.valid is not None:
            v = info.valid
            err_console.print(
                f"epoch {info.epoch}/{info.epochs}: train loss {v['train_loss']:.4f}, valid "
                f"NLL {v['valid_nll']:.4f}, class acc {v['valid_class_acc']:.3f}, "
                f"none rate {v['valid_none_rate']:.3f} (human "
                f"{v.get('valid_human_none_rate', float('nan')):.3f})", markup=False)

    return on_progress


def _as_option_error(exc: Exception) -> Exception:
    """A config field's error named by its option: the engine's messages begin with the field
    (``human_repeats must be …`` → ``--human-repeats: human_repeats must be …``)."""
    from vinci_cli.errors import InputError

    return InputError(f"--{str(exc).split()[0].replace('_', '-')}: {exc}")


@recogniser_app.command("train")
def train(
    data: Annotated[list[Path], typer.Option("--data", help="Labelled .npz of teacher "
                                             "samples (the classes); repeat to merge several "
                                             "with the same classes.")],
    negatives: Annotated[Path, typer.Option("--negatives", help="Folder of Quick, Draw! "
                                            "CLASS.ndjson files; those not among the classes "
                                            "are 'none' (some held out).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output folder (a new or empty one, "
                                      "or this training's with --resume).")],
    epochs: Annotated[int | None, typer.Option(
        help="Training epochs. [default: 9]")] = None,
    per_class: Annotated[int | None, typer.Option(
        help="Teacher samples of each class per epoch. [default: 1000]")] = None,
    channels: Annotated[str | None, typer.Option(
        help="The four convolutions' channels, comma-separated. [default: 24,48,96,128]"
    )] = None,
    hidden: Annotated[int | None, typer.Option(
        help="Units of the hidden layer. [default: 128]")] = None,
    jitter_scribbles: Annotated[bool, typer.Option(
        "--jitter-scribbles", help="Make a quarter of the 'none' scribbles jittery random "
        "walks (an untrained agent's strokes).")] = False,
    order_channel: Annotated[bool, typer.Option(
        "--order-channel", help="Give the network a second input channel with the strokes' "
        "order (first stroke's ink 1, last's 0.25).")] = False,
    balance_sources: Annotated[bool, typer.Option(
        "--balance-sources", help="Draw each class's samples of an epoch equally from each "
        "--data file instead of uniformly from their union.")] = False,
    none_classes: Annotated[bool, typer.Option(
        "--none-classes", help="Give each negative class its own output, summed into "
        "'none' in use (so human strokes alone are no evidence of 'none').")] = False,
    smooth: Annotated[float | None, typer.Option(
        help="Probability of smoothing a training drawing's strokes once (teacher strokes "
        "are jaggier than people's). [default: 0]")] = None,
    human_repeats: Annotated[int | None, typer.Option(
        help="Times each human drawing of the training negative classes enters an epoch "
        "(augmented afresh each time). [default: 1]")] = None,
    warp: Annotated[float | None, typer.Option(
        help="Largest amplitude of a smooth random bend of each training drawing, a share "
        "of its size (e.g. 0.05); 0 is off. [default: 0]")] = None,
    label_smoothing: Annotated[float | None, typer.Option(
        help="Label smoothing ε of the training loss (e.g. 0.1); 0 is off. [default: 0]"
    )] = None,
    ema: Annotated[float | None, typer.Option(
        help="Keep a moving average of the weights with this decay (e.g. 0.999) and use it "
        "instead of the last weights; 0 is off. [default: 0]")] = None,
    network: Annotated[str | None, typer.Option(
        metavar="cnn|sequence", help="The network: the raster CNN, or the stroke-sequence "
        "net (1-D convolutions and a bidirectional LSTM over the points in drawing order; "
        "--channels/--hidden/--order-channel/--style shape the CNN only). [default: cnn]"
    )] = None,
    grad_clip: Annotated[float | None, typer.Option(
        help="Largest gradient norm of a step (1 for the sequence net); 0 is off. "
        "[default: 0]")] = None,
    precision: Annotated[str | None, typer.Option(
        metavar="fp32|bf16", help="Arithmetic of the training steps: fp32, or bf16 (the "
        "network in bfloat16 under autocast; loss, weights and calibration in fp32). "
        "[default: fp32]")] = None,
    seed: Annotated[int, typer.Option(help="Seed of every random draw.")] = 0,
    style: Annotated[str, typer.Option(help="Input style: 'quickdraw' puts every sketch "
                                       "(training and use) in Quick, Draw!'s simplified "
                                       "style before rasterising; 'none' draws it as given."
                                       )] = "none",
    none_weight: Annotated[float, typer.Option(help="Loss weight of 'none' (the classes "
                                               "weigh 1).")] = 1.0,
    threads: Annotated[int, typer.Option(help="Torch CPU threads.")] = 1,
    resume: Annotated[bool, typer.Option("--resume", help="Continue the checkpoint in -o "
                                         "(same options).")] = False,
    device: Annotated[DeviceChoice, typer.Option(help="Where torch runs.")] = DeviceChoice.auto,
) -> None:
    """Train a recogniser: a small CNN on 64x64 rasters (or, with --network sequence, a
    stroke-sequence net), the classes + 'none', calibrated by one temperature; writes
    model.safetensors and config.json into -o."""
    import time

    import torch

    from vinci_cli.creativity import recogniser_augment as ra
    from vinci_cli.creativity import recogniser_train as rt
    from vinci_cli.device import resolve_device
    from vinci_cli.errors import InputError

    if threads < 1:
        raise InputError(f"--threads must be at least 1, got {threads}")
    if epochs is not None and epochs < 1:
        raise InputError(f"--epochs must be at least 1, got {epochs}")
    if not none_weight > 0:
        raise InputError(f"--none-weight must be a positive number, got {none_weight}")
    torch.set_num_threads(threads)
    from vinci_cli.creativity.recogniser import NetConfig

    net_kw: dict[str, Any] = {"style": style, "order_channel": order_channel}
    if channels is not None:
        try:
            net_kw["channels"] = tuple(int(c) for c in channels.split(","))
        except ValueError:
            raise InputError(f"--channels must be 4 comma-separated integers, got "
                             f"{channels!r}") from None
    if hidden is not None:
        net_kw["hidden"] = hidden
    try:
        net = NetConfig(**net_kw)
    except InputError as exc:
        raise InputError(f"--style/--channels/--hidden: {exc}") from None
    given: dict[str, Any] = {
        "epochs": epochs, "per_class": per_class, "jitter_scribbles": jitter_scribbles or None,
        "none_classes": none_classes or None, "balance_sources": balance_sources or None,
        "ema": ema, "human_repeats": human_repeats,
        "label_smoothing": label_smoothing, "precision": precision, "network": network,
        "grad_clip": grad_clip}
    aug_kw = {k: v for k, v in (("smooth", smooth), ("warp", warp)) if v is not None}
    if aug_kw:
        try:
            given["augment"] = ra.Augment(**aug_kw)
        except InputError as exc:
            raise _as_option_error(exc) from None
    try:
        config = rt.TrainConfig(seed=seed, none_weight=none_weight, net=net,
                                **{k: v for k, v in given.items() if v is not None})
    except InputError as exc:
        raise _as_option_error(exc) from None
    dev = resolve_device(device.value)
    t0 = time.perf_counter()
    teachers, sources = rt.load_teacher_sources(data)
    neg = rt.load_negatives(negatives, teachers.classes, config)
    err_console.print(
        f"{len(teachers.train.sketches)} teacher samples of {len(teachers.classes)} classes; "
        f"{len(neg.train)} human drawings of {len(neg.split.train)} negative classes "
        f"({len(neg.split.valid)} for validation, {len(neg.split.held_out)} held out); on "
        f"{dev}", markup=False)
    with step_progress("train", "loss {task.fields[loss]}", tty_only=False) as progress:
        task = progress.add_task("train", total=None, loss="—")
        rec = rt.train(teachers, neg, out, config, resume=resume, device=dev,
                       provenance=rt.provenance(data, negatives), sources=sources,
                       on_progress=_callback(progress, task))
    err_console.print(
        f"recogniser of {len(rec.classes)} classes + none ({rec.none_outputs} output"
        f"{'s' if rec.none_outputs > 1 else ''}) in {out} "
        f"({time.perf_counter() - t0:.0f} s): temperature {rec.temperature:.3f}, "
        f"threshold {rec.threshold:.2f}", markup=False)


@recogniser_app.command("combine")
def combine(
    members: Annotated[list[Path], typer.Argument(
        help="Two or more recogniser folders trained on the same classes and negative split "
        "(e.g. a CNN and a sequence net).", show_default=False)],
    data: Annotated[list[Path], typer.Option("--data", help="The labelled .npz files the "
                                             "members were trained on (their validation "
                                             "split calibrates the ensemble).")],
    negatives: Annotated[Path, typer.Option("--negatives", help="The Quick, Draw! folder "
                                            "the members were trained with.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output folder (a new or empty "
                                      "one).")],
    weights: Annotated[str, typer.Option(
        metavar="fp16|int8|fp32", help="How the weights are stored: int8 (one scale a row) "
        "is half the size of fp16.")] = "fp16",
    threads: Annotated[int, typer.Option(help="Torch CPU threads.")] = 1,
) -> None:
    """Combine recognisers into one: their log-probabilities summed with equal weights (a
    product of experts), one temperature and threshold fitted again on the validation
    split."""
    import torch

    from vinci_cli import folders
    from vinci_cli.creativity import recogniser_train as rt
    from vinci_cli.creativity.recogniser import WEIGHT_FORMATS, Recogniser
    from vinci_cli.creativity.recogniser_ensemble import combine as combine_members
    from vinci_cli.creativity.recogniser_ensemble import member_config
    from vinci_cli.errors import InputError

    if threads < 1:
        raise InputError(f"--threads must be at least 1, got {threads}")
    if weights not in WEIGHT_FORMATS:
        raise InputError(f"--weights must be one of {', '.join(WEIGHT_FORMATS)}, got "
                         f"{weights!r}")
    if len(members) < 2:
        raise InputError(f"combine needs at least 2 recogniser folders, got {len(members)}")
    torch.set_num_threads(threads)
    recs = [Recogniser.load(m) for m in members]
    names = [str(m) for m in members]
    config = member_config(recs[0], names[0])
    teachers = rt.load_teachers(data)
    neg = rt.load_negatives(negatives, teachers.classes, config)
    with folders.writing(out, folders.RECOGNISER_ENSEMBLE, option="-o") as folder:
        rec = combine_members(recs, names, teachers, neg)
        rec.save(folder, weights)
    size = (out / "model.safetensors").stat().st_size
    err_console.print(
        f"ensemble of {len(recs)} recognisers in {out} ({size / 1e6:.2f} MB of {weights} "
        f"weights): temperature {rec.temperature:.3f}, threshold {rec.threshold:.2f}, "
        f"validation class acc {rec.metadata['training']['valid_class_acc']:.3f}",
        markup=False)


def register(app: typer.Typer) -> None:
    app.add_typer(recogniser_app, name="recogniser")
