"""Sketch-RNN pre-training: the loop and its checkpoints (Ha & Eck 2017, §3.3; magenta's
``sketch_rnn_train.py``).

The loss is ``L_R + w_KL · max(L_KL, KL_min)`` (eq. 12) with magenta's KL-weight annealing
and learning-rate decay (:mod:`vinci_cli.model.pretrain_config`); gradients are clipped
elementwise to ±``grad_value_clip`` (magenta's ``clip_by_value``) and Adam optimises. The
data and batches are :mod:`vinci_cli.model.pretrain_data`.

A run directory holds the model (``model.safetensors`` + ``config.json``, loadable as a
model directory), the checkpoint (``checkpoint.safetensors``: full-precision weights and
Adam moments; ``checkpoint.json``: format, ``format_version``, step, metrics rows, wall
time), ``pretrain.json`` (the run's settings), ``metrics.csv`` and ``loss.png``. Every file
is written atomically at each epoch's end, at the end of the run and on Ctrl-C,
``checkpoint.json`` last. There is no generator state to save: the data order of epoch
``e`` is a permutation derived from ``(seed, e)`` and the randomness of step ``t`` from
``(seed, t)``, so a resumed run continues exactly as an uninterrupted one. No pickle is
ever read: the old ``trainer.pt`` checkpoints are refused. The folder carries the marker
``.vinci-folder.json`` (kind ``pretrain-run``) and is locked while a run writes it.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
from numpy.typing import NDArray
from safetensors import SafetensorError
from safetensors.torch import load as st_load
from safetensors.torch import save as st_save

from vinci_cli import fileio, folders
from vinci_cli.device import keep_freed_memory
from vinci_cli.errors import InputError, TrainingError
from vinci_cli.model.classes import bind_class
from vinci_cli.model.pretrain_config import PretrainConfig, kl_weight, learning_rate
from vinci_cli.model.pretrain_curves import plot_curves, write_metrics
from vinci_cli.model.pretrain_data import (
    SketchBatch,
    Sketches,
    Splits,
    data_label,
    epoch_batches,
    load_data,
    make_batch,
    prepare,
    steps_per_epoch,
)
from vinci_cli.model.scoring import sketch_nll
from vinci_cli.model.sketch_rnn import Losses, SketchRNN, SketchRNNConfig, weighted_loss
from vinci_cli.precision import autocast
from vinci_cli.seeding import derive_seed, torch_generator
from vinci_cli.sketch import strokes as S

CHECKPOINT_FILE = "checkpoint.json"
CHECKPOINT_WEIGHTS = "checkpoint.safetensors"
CHECKPOINT_FORMAT = "vinci-pretrain-checkpoint"
CHECKPOINT_VERSION = 2
"""Version 1 was the pickled ``trainer.pt``; version 2 is safetensors + JSON."""
OLD_CHECKPOINT_FILE = "trainer.pt"
SETTINGS_FILE = "pretrain.json"
METRICS_FILE = "metrics.csv"
CURVE_FILE = "loss.png"


def holds_run(out_dir: str | Path) -> bool:
    """Whether ``out_dir`` already holds a pre-training run (either checkpoint format)."""
    out = Path(out_dir)
    return (out / CHECKPOINT_FILE).exists() or (out / OLD_CHECKPOINT_FILE).exists()


def _init_source(out: Path) -> str | None:
    """The model a run in ``out`` trains further (``--init``), or None for a new model."""
    try:
        source = json.loads((out / SETTINGS_FILE).read_text(encoding="utf-8")).get("init")
    except (OSError, ValueError, AttributeError) as exc:
        raise InputError(f"--resume: {out / SETTINGS_FILE} is unreadable ({exc})") from None
    return source if source is None else str(source)


def load_settings(out_dir: str | Path
                  ) -> tuple[str | list[str], PretrainConfig, SketchRNNConfig]:
    """The data spec and configs a run in ``out_dir`` was started with (``pretrain.json``)."""
    out = Path(out_dir)
    _refuse_old_checkpoint(out)
    path = out / SETTINGS_FILE
    if not path.is_file() or not (out / CHECKPOINT_FILE).is_file():
        raise InputError(
            f"--resume: {out} holds no pre-training checkpoint "
            f"({SETTINGS_FILE} and {CHECKPOINT_FILE})"
        )
    try:
        settings = json.loads(path.read_text(encoding="utf-8"))
        cfg = PretrainConfig.from_dict(settings["pretrain"])
        model_cfg = SketchRNNConfig.from_dict(settings["model_request"])
        raw = settings["data"]
        data: str | list[str] = (str(raw) if not isinstance(raw, list)
                                 else [str(d) for d in raw])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"--resume: {path} is unreadable ({exc})") from None
    return data, cfg, model_cfg


def _refuse_old_checkpoint(out: Path) -> None:
    old = out / OLD_CHECKPOINT_FILE
    if old.exists() and not (out / CHECKPOINT_FILE).exists():
        # A pickle can run code when loaded: it is never opened, only refused.
        raise InputError(
            f"--resume: {old} is a pre-training checkpoint of the old format version 1 "
            f"(pickle); it cannot be resumed, start a new run"
        )


def read_checkpoint(out_dir: str | Path) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """``checkpoint.json`` (checked for its format and version) and its tensors."""
    out = Path(out_dir)
    _refuse_old_checkpoint(out)
    path = out / CHECKPOINT_FILE
    try:
        state = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"--resume: {path} is unreadable ({exc})") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise InputError(f"--resume: {path} is not a {CHECKPOINT_FORMAT} file")
    if state.get("format_version") != CHECKPOINT_VERSION:
        raise InputError(
            f"--resume: {path} has format_version {state.get('format_version')!r}; this Vinci "
            f"resumes version {CHECKPOINT_VERSION} only"
        )
    missing = [k for k in ("step", "rows", "elapsed") if k not in state]
    if missing:
        raise InputError(f"--resume: {path} is damaged (no {', '.join(missing)})")
    weights = out / str(state.get("weights", CHECKPOINT_WEIGHTS))
    try:
        tensors = st_load(weights.read_bytes())
    except (OSError, SafetensorError) as exc:
        raise InputError(f"--resume: cannot read the checkpoint {weights} ({exc})") from None
    bad = next((k for k, t in tensors.items()
                if t.is_floating_point() and not bool(torch.isfinite(t).all())), None)
    if bad is not None:
        raise InputError(f"--resume: the checkpoint {weights} holds NaN or infinite values "
                         f"(tensor {bad}); the run cannot continue from it")
    return state, tensors


# --------------------------------------------------------------------------- run



class StepInfo(NamedTuple):
    """What the progress display gets after each step (and each validation)."""

    step: int
    total_steps: int
    epoch: int
    loss: float | None
    """Mean training loss of the latest logged rows; None before the first (step < log_every)."""
    recon: float | None
    kl: float | None
    valid_nll: float | None
    """Latest validation per-step pixel NLL (``vinci score``'s definition)."""
    valid_recon: float | None


class PretrainResult(NamedTuple):
    """How a run ended."""

    out_dir: Path
    step: int
    total_steps: int
    interrupted: bool
    valid: dict[str, float]
    """The last validation's recon, kl, loss, nll."""
    wall_s: float
    n_train: int
    dropped: int


def _tensors(batch: SketchBatch, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    return (torch.from_numpy(batch.x5).to(device), torch.from_numpy(batch.lengths).to(device))


def batch_losses(
    model: SketchRNN,
    batch: SketchBatch,
    n_max: int,
    device: torch.device,
    generator: torch.Generator | None,
) -> Losses:
    """The model's loss terms on ``batch``, normalised by ``N_max`` as in magenta.

    The model divides its sums by the batch's padded length T; multiplying by T / N_max
    gives magenta's normalisation. Only the repeated end tokens after the first (which
    carry nothing to learn) are left out of L_p.
    """
    x5, lengths = _tensors(batch, device)
    labels = None if batch.labels is None else torch.from_numpy(batch.labels).to(device)
    out = model.losses(x5, lengths, generator, labels=labels)
    k = x5.shape[1] / n_max
    return Losses(out.recon * k, out.kl, out.offset * k, out.pen * k)



@torch.no_grad()
def evaluate(
    model: SketchRNN,
    sketches: Sketches,
    max_len: int,
    cfg: PretrainConfig,
    step: int,
    device: torch.device,
    pixels: Sketches | None = None,
    labels: NDArray[np.int64] | None = None,
) -> dict[str, float]:
    """Validation: mean recon, KL and weighted loss over ``sketches`` (no augmentation),
    and the per-step pixel NLL of ``vinci score`` on ``pixels`` (the same sketches in
    pixels) when given (a class model scores each sketch as its own class). z is sampled
    with a generator fixed by ``cfg.seed``."""
    was_training = model.training
    model.eval()
    gen = torch.Generator(device=device)
    gen.manual_seed(derive_seed(cfg.seed, 3, 0))
    totals = {"recon": 0.0, "kl": 0.0, "offset": 0.0, "pen": 0.0}
    n = len(sketches)
    by_length = np.argsort([len(s) for s in sketches], kind="stable")
    for lo in range(0, n, cfg.batch_size):
        idx = by_length[lo : lo + cfg.batch_size]
        out = batch_losses(
            model, make_batch(sketches, idx, max_len, cfg, None, labels), max_len, device, gen
        )
        for key in totals:
            totals[key] += float(getattr(out, key)) * len(idx)
    result = {k: v / n for k, v in totals.items()}
    w = kl_weight(cfg, step)
    result["loss"] = result["recon"] + w * max(result["kl"], cfg.kl_tolerance)
    if not model.config.conditional:
        result["loss"] = result["recon"]
    if pixels is not None and labels is not None and model.config.classes:
        nll = [sketch_nll(bind_class(model, int(k)), [p for p, c in zip(pixels, labels,
                                                                     strict=True) if c == k])
               for k in np.unique(labels)]
        result["nll"] = float(np.mean(np.concatenate([n[0] for n in nll])))
    elif pixels is not None:
        result["nll"] = float(np.mean(sketch_nll(model, list(pixels))))
    model.train(was_training)
    return result


def _with_heads(config: SketchRNNConfig, rank: int) -> SketchRNNConfig:
    """``--init``'s own config, with class heads of ``rank`` added when it has none."""
    if not rank or rank == config.class_head_rank:
        return config
    if config.class_head_rank:
        raise InputError(f"--class-head-rank {rank}: the --init model already has class heads "
                         f"of rank {config.class_head_rank}")
    return replace(config, class_head_rank=rank)


def _build_model(config: SketchRNNConfig, seed: int) -> SketchRNN:
    """A fresh model whose initial weights are fixed by ``seed``."""
    return SketchRNN(config, generator=torch_generator(derive_seed(seed, 5, 0)))


class Pretrainer:
    """One pre-training run in ``out_dir``: build or resume, train, checkpoint."""

    def __init__(
        self,
        out_dir: str | Path,
        data: str | Path | Sequence[str | Path],
        cfg: PretrainConfig,
        model_config: SketchRNNConfig,
        device: torch.device,
        splits: Splits | None = None,
        init: SketchRNN | None = None,
        init_source: str | None = None,
    ) -> None:
        """``init``: train it further (its shape, classes, scale factor; fresh Adam) instead of
        a new model; a resumed one passes ``init_source`` (its name) alone."""
        self.out_dir = Path(out_dir)
        self.data: str | list[str] = (str(data) if isinstance(data, str | Path)
                                      else [str(d) for d in data])
        self.cfg = cfg
        self.device = device
        if init is not None:
            model_config = _with_heads(init.config, model_config.class_head_rank)
            init_source = init_source or "a model"
        self.init_source = init_source
        raw = splits if splits is not None else load_data(data, cfg)
        # a model trained further keeps its units: offsets divided by its own scale factor
        prep = prepare(raw, model_config.max_seq_len, cfg.offset_limit,
                       model_config.scale_factor if init_source is not None else None)
        self.prep = prep
        # The valid split in pixels (clipped and filtered) for the vinci-score NLL.
        self.valid_pixels = [S.denormalise(s, prep.scale_factor) for s in prep.splits.valid]
        self.requested_config = model_config
        # labelled data (teacher samples) make a class-conditional model of its classes
        classes = prep.splits.classes if prep.splits.labels is not None else ()
        if init_source is not None and classes != model_config.classes:
            raise InputError(f"--data {data_label(self.data)}: its classes "
                             f"({', '.join(classes) or 'none'}) are not those of --init "
                             f"{init_source} ({', '.join(model_config.classes) or 'none'})")
        self.model_config = replace(
            model_config, scale_factor=prep.scale_factor, max_seq_len=prep.max_len,
            classes=classes,
        )
        if self.model_config.class_head_rank and not classes:
            raise InputError(f"--class-head-rank: --data {data_label(self.data)} has no "
                             "classes (class heads need a labelled set)")
        labels = prep.splits.labels
        self.train_labels, self.valid_labels = (labels[0], labels[1]) if labels else (None, None)
        self.model = _build_model(self.model_config, cfg.seed).to(device)
        if init is not None:
            # Class heads added to a model without them start at zero (model/class_head.py).
            missing, unexpected = self.model.load_state_dict(init.state_dict(), strict=False)
            if unexpected or any(not k.startswith("decoder.class_head.") for k in missing):
                raise InputError(f"--init {init_source}: its weights do not fit the model "
                                 f"({', '.join(unexpected or missing)})")
        if cfg.freeze_encoder:
            if self.model.encoder is None:
                raise InputError("--freeze-encoder: the model has no encoder (--unconditional)")
            # No gradient reaches them, so Adam leaves them (and keeps no state for them).
            self.model.encoder.requires_grad_(False)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=cfg.learning_rate)
        self.step = 0
        self.rows: list[dict[str, Any]] = []
        self.elapsed = 0.0
        self.last_valid: dict[str, float] = {}
        self.last_train: dict[str, float] = {}
        self.train_lengths = np.array([len(t) for t in prep.splits.train], dtype=np.int64)
        self._epoch: tuple[int, list[NDArray[np.int64]]] | None = None
        self.resumed = False
        """Whether this run continues ``out_dir``'s checkpoint (set by :meth:`resume`)."""

    # -- persistence ---------------------------------------------------------------

    @classmethod
    def resume(
        cls,
        out_dir: str | Path,
        device: torch.device,
        *,
        epochs: int | None = None,
        steps: int | None = None,
        splits: Splits | None = None,
    ) -> Pretrainer:
        """Reopen a run directory; ``epochs``/``steps`` may extend the run."""
        out = Path(out_dir)
        data, cfg, model_cfg = load_settings(out)
        if epochs is not None:
            cfg = replace(cfg, epochs=epochs, steps=None)
        if steps is not None:
            cfg = replace(cfg, steps=steps)
        state, tensors = read_checkpoint(out)
        init_source = _init_source(out)
        run = cls(out, data, cfg, model_cfg, device, splits=splits, init_source=init_source)
        try:
            saved = SketchRNN.load(out, device=device)
        except InputError as exc:
            raise InputError(f"--resume: {exc}") from None
        if saved.config != run.model_config:
            raise InputError(f"--resume: {out}'s model does not match its data and settings")
        run._load_tensors(tensors, out / CHECKPOINT_WEIGHTS)
        run.step = int(state["step"])
        run.rows = list(state["rows"])
        run.elapsed = float(state["elapsed"])
        run.last_valid = dict(state.get("last_valid") or {})
        train_rows = [r for r in run.rows if r["split"] == "train"]
        run.last_train = dict(train_rows[-1]) if train_rows else {}
        run.resumed = True
        return run

    def _load_tensors(self, tensors: dict[str, torch.Tensor], path: Path) -> None:
        """Model weights and Adam moments from :meth:`_tensors_to_save`'s names."""
        model = {k[len("model.") :]: v for k, v in tensors.items() if k.startswith("model.")}
        adam: dict[int, dict[str, torch.Tensor]] = {}
        for key, value in tensors.items():
            if key.startswith("adam."):
                _, index, name = key.split(".", 2)
                adam.setdefault(int(index), {})[name] = value
        try:
            self.model.load_state_dict(model)
            # The param groups are this run's own (lr is set every step), the state is saved.
            groups = self.optimizer.state_dict()["param_groups"]
            self.optimizer.load_state_dict({"state": adam, "param_groups": groups})
        except (RuntimeError, ValueError, KeyError) as exc:
            raise InputError(f"--resume: {path} does not match the run's model ({exc})") from None

    def _tensors_to_save(self) -> dict[str, torch.Tensor]:
        # Full-precision weights here make resume exact even when the model is stored float16.
        out = {
            f"model.{k}": v.detach().cpu().clone().contiguous()
            for k, v in self.model.state_dict().items()
        }
        for index, state in self.optimizer.state_dict()["state"].items():
            for name, value in state.items():
                out[f"adam.{index}.{name}"] = value.detach().cpu().clone().contiguous()
        return out

    def save(self) -> None:
        """Checkpoint everything atomically; ``checkpoint.json`` is written last, so a run
        directory with one always has every file it names."""
        self.out_dir.mkdir(parents=True, exist_ok=True)
        fileio.write_json(
            self.out_dir / SETTINGS_FILE,
            {
                "data": self.data,
                **({"init": self.init_source} if self.init_source is not None else {}),
                "pretrain": asdict(self.cfg),
                "model_request": self.requested_config.to_dict(),
                "scale_factor": self.prep.scale_factor,
                "n_train": len(self.prep.splits.train),
                "dropped": self.prep.dropped,
            },
        )
        fileio.write_bytes(
            self.out_dir / CHECKPOINT_WEIGHTS,
            st_save(self._tensors_to_save(), metadata={"format": CHECKPOINT_FORMAT}),
        )
        write_metrics(self.out_dir / METRICS_FILE, self.rows)
        plot_curves(self.out_dir / CURVE_FILE, self.rows)
        self.model.save(
            self.out_dir,
            float16=self.cfg.float16,
            metadata={
                "source": f"vinci pretrain --data {data_label(self.data)}"
                + (f" --init {self.init_source}" if self.init_source is not None else ""),
                "step": self.step,
                "valid": self.last_valid,
            },
        )
        fileio.write_json(
            self.out_dir / CHECKPOINT_FILE,
            {
                "format": CHECKPOINT_FORMAT,
                "format_version": CHECKPOINT_VERSION,
                "weights": CHECKPOINT_WEIGHTS,
                "step": self.step,
                # No generator state: every draw derives from (seed, step), see the module doc.
                "seed": self.cfg.seed,
                "elapsed": self.elapsed,
                "last_valid": self.last_valid,
                "rows": self.rows,
            },
        )

    # -- training --------------------------------------------------------------------

    @property
    def steps_per_epoch(self) -> int:
        return steps_per_epoch(len(self.prep.splits.train), self.cfg.batch_size)

    @property
    def total_steps(self) -> int:
        return (
            self.cfg.steps if self.cfg.steps is not None else self.cfg.epochs * self.steps_per_epoch
        )

    def train_step(self) -> dict[str, float]:
        """One optimizer step on the batch of the current global step."""
        cfg, step = self.cfg, self.step
        train = self.prep.splits.train
        epoch, k = divmod(step, self.steps_per_epoch)
        if self._epoch is None or self._epoch[0] != epoch:
            self._epoch = (
                epoch,
                epoch_batches(cfg.seed, epoch, self.train_lengths, cfg.batch_size, cfg.length_pool),
            )
        idx = self._epoch[1][k]
        rng = np.random.default_rng(derive_seed(cfg.seed, 2, step))
        batch = make_batch(train, idx, self.prep.max_len, cfg, rng, self.train_labels)
        gen = torch.Generator(device=self.device)
        gen.manual_seed(derive_seed(cfg.seed, 4, step))
        lr, w = learning_rate(cfg, step), kl_weight(cfg, step)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        self.model.train()
        with autocast(self.device, cfg.precision):
            out = batch_losses(self.model, batch, self.prep.max_len, self.device, gen)
        loss = (
            weighted_loss(out, kl_weight=w, kl_tolerance=cfg.kl_tolerance)
            if self.model_config.conditional
            else out.recon
        )
        if not torch.isfinite(loss):
            raise TrainingError(
                f"the loss became {float(loss)} at step {step}; the last "
                f"checkpoint in {self.out_dir} is kept"
            )
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_value_(self.model.parameters(), cfg.grad_value_clip)
        self.optimizer.step()
        self.step += 1
        return {
            "loss": loss.item(),
            "recon": out.recon.item(),
            "kl": out.kl.item(),
            "offset": out.offset.item(),
            "pen": out.pen.item(),
            "lr": lr,
            "kl_weight": w,
        }

    def validate(self) -> dict[str, float]:
        result = evaluate(
            self.model,
            self.prep.splits.valid,
            self.prep.max_len,
            self.cfg,
            self.step,
            self.device,
            self.valid_pixels,
            self.valid_labels,
        )
        self.last_valid = result
        self.rows.append(
            {
                "step": self.step,
                "epoch": self.step / self.steps_per_epoch,
                "split": "valid",
                **result,
                "lr": learning_rate(self.cfg, self.step),
                "kl_weight": kl_weight(self.cfg, self.step),
                "wall_s": round(self.elapsed, 2),
            }
        )
        return result

    def run(self, on_step: Callable[[StepInfo], None] | None = None) -> PretrainResult:
        """Train to ``total_steps``; Ctrl-C checkpoints and returns ``interrupted=True``.

        The run holds ``out_dir``'s lock (:mod:`vinci_cli.folders`) while it writes: a new
        run needs a missing or empty folder, a resumed one a pre-training run's."""
        option = "--resume" if self.resumed else "--run-dir"
        if self.device.type == "cpu":
            keep_freed_memory()  # 4–9 % a step (docs/benchmarks.md), as DDPG's loop does
        with folders.writing(self.out_dir, folders.PRETRAIN_RUN, resume=self.resumed,
                             option=option):
            return self._run(on_step)

    def _run(self, on_step: Callable[[StepInfo], None] | None) -> PretrainResult:
        cfg, per, total = self.cfg, self.steps_per_epoch, self.total_steps
        interrupted = False
        acc: list[dict[str, float]] = []
        t_mark = time.perf_counter()
        try:
            if self.step == 0 and not self.rows:
                self.validate()
            while self.step < total:
                acc.append(self.train_step())
                now = time.perf_counter()
                self.elapsed += now - t_mark
                t_mark = now
                if len(acc) == cfg.log_every or self.step == total:
                    mean = {k: float(np.mean([a[k] for a in acc])) for k in acc[0]}
                    self.last_train = mean
                    self.rows.append(
                        {
                            "step": self.step,
                            "epoch": self.step / per,
                            "split": "train",
                            **mean,
                            "nll": None,
                            "wall_s": round(self.elapsed, 2),
                        }
                    )
                    acc = []
                end_of_epoch = self.step % per == 0
                if (
                    end_of_epoch
                    or (cfg.eval_every and self.step % cfg.eval_every == 0)
                    or self.step == total
                ):
                    self.validate()
                    t_mark = time.perf_counter()
                if end_of_epoch and self.step < total:
                    self.save()
                    t_mark = time.perf_counter()
                if on_step is not None:
                    last = self.last_train
                    on_step(
                        StepInfo(
                            self.step,
                            total,
                            self.step // per,
                            last.get("loss"),
                            last.get("recon"),
                            last.get("kl"),
                            self.last_valid.get("nll"),
                            self.last_valid.get("recon"),
                        )
                    )
        except KeyboardInterrupt:
            interrupted = True
        self.save()
        return PretrainResult(
            self.out_dir,
            self.step,
            total,
            interrupted,
            dict(self.last_valid),
            self.elapsed,
            len(self.prep.splits.train),
            self.prep.dropped,
        )


def pretrain(
    out_dir: str | Path,
    data: str | Path | Sequence[str | Path],
    cfg: PretrainConfig | None = None,
    model_config: SketchRNNConfig | None = None,
    device: str | torch.device = "cpu",
    on_step: Callable[[StepInfo], None] | None = None,
    splits: Splits | None = None,
    init: SketchRNN | None = None,
    init_source: str | None = None,
) -> PretrainResult:
    """Train a new Sketch-RNN (or ``init`` further) on ``data`` into ``out_dir`` (missing
    or empty)."""
    folders.check(out_dir, folders.PRETRAIN_RUN)  # before the data is loaded
    run = Pretrainer(
        out_dir,
        data,
        cfg or PretrainConfig(),
        model_config or SketchRNNConfig(),
        torch.device(device),
        splits=splits,
        init=init,
        init_source=init_source,
    )
    return run.run(on_step)


def resume_pretrain(
    out_dir: str | Path,
    device: str | torch.device = "cpu",
    *,
    epochs: int | None = None,
    steps: int | None = None,
    on_step: Callable[[StepInfo], None] | None = None,
    splits: Splits | None = None,
) -> PretrainResult:
    """Continue the run in ``out_dir`` exactly where its last checkpoint left it."""
    run = Pretrainer.resume(
        out_dir, torch.device(device), epochs=epochs, steps=steps, splits=splits
    )
    return run.run(on_step)
