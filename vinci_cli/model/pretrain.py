"""Sketch-RNN pre-training (Ha & Eck 2017, §3.3; magenta's ``sketch_rnn_train.py``).

Data are stroke-3 pixel sketches (a sketch-rnn ``.npz``, a Quick, Draw! ``.ndjson`` or
Vinci's own doodles, :mod:`vinci_cli.sketch.doodles`). As in magenta's ``DataLoader``: sketches
longer than ``max_seq_len`` rows are dropped, offsets are clipped to ±``offset_limit``
pixels and divided by the training set's scale factor (the std of its offsets, stored in
the model config as ``scale_factor``); every batch is augmented (a random x/y scale and
random dropping of points inside strokes) and padded to stroke-5 of ``N_max`` rows with
end tokens.

The loss is ``L_R + w_KL · max(L_KL, KL_min)`` (eq. 12) with magenta's KL-weight annealing
``w_step = w − (w − w_start)·R^step``, the learning rate decays as
``(lr − lr_min)·decay^step + lr_min``, and gradients are clipped elementwise to
±``grad_clip`` (magenta's ``clip_by_value``). Adam optimises.

A run directory holds the model (``model.safetensors`` + ``config.json``, loadable as a
model directory), ``trainer.pt`` (optimizer and run state), ``pretrain.json`` (the run's
settings), ``metrics.csv`` and ``loss.png``; every file is written atomically at each
epoch's end, at the end of the run and on Ctrl-C. The data order of epoch ``e`` is a
permutation derived from ``(seed, e)`` and the randomness of step ``t`` from
``(seed, t)``, so a resumed run continues exactly as an uninterrupted one.
"""

from __future__ import annotations

import csv
import io
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
from numpy.typing import NDArray

from vinci_cli import fileio
from vinci_cli.errors import DataFormatError, InputError, TrainingError
from vinci_cli.model.sketch_rnn import Losses, SketchRNN, SketchRNNConfig, weighted_loss
from vinci_cli.seeding import derive_seed, torch_generator
from vinci_cli.sketch import strokes as S

TRAINER_FILE = "trainer.pt"
SETTINGS_FILE = "pretrain.json"
METRICS_FILE = "metrics.csv"
CURVE_FILE = "loss.png"
SHAPES = "shapes"
"""The ``--data`` value that trains on Vinci's own procedural doodles."""

Sketches = list[NDArray[np.float32]]


# --------------------------------------------------------------------------- settings


@dataclass(frozen=True)
class PretrainConfig:
    """Training hyperparameters; defaults follow magenta's sketch_rnn HParams."""

    batch_size: int = 100
    """Sketches per minibatch."""
    learning_rate: float = 1e-3
    """Adam's initial learning rate."""
    decay_rate: float = 0.9999
    """Per-step learning-rate decay: lr_t = (lr − lr_min)·decay^t + lr_min."""
    min_learning_rate: float = 1e-5
    """The floor the learning rate decays to."""
    grad_clip: float = 1.0
    """Clip every gradient element to ±grad_clip (magenta's clip_by_value)."""
    kl_weight: float = 0.5
    """Final weight w_KL of the KL term (eq. 12)."""
    kl_weight_start: float = 0.01
    """KL weight at step 0; annealed towards kl_weight."""
    kl_decay_rate: float = 0.99995
    """Annealing rate R: w_t = w − (w − w_start)·R^t."""
    kl_tolerance: float = 0.2
    """KL_min: the KL term is max(L_KL, kl_tolerance), so small KL is not pushed lower."""
    random_scale_factor: float = 0.15
    """Augmentation: x and y are scaled by independent factors in [1 − f, 1 + f]."""
    augment_stroke_prob: float = 0.10
    """Augmentation: probability of dropping a point inside a stroke (merging its offset)."""
    offset_limit: float = 1000.0
    """Offsets are clipped to ±offset_limit pixels before normalising (magenta's limit)."""
    length_pool: int = 20
    """Batches per length-sorting pool: each epoch's shuffled data is cut into pools of this
    many batches and sorted by length inside a pool, so a batch pads only to its own longest
    sketch (1 = plain random batches)."""
    epochs: int = 10
    """Passes over the training set (ignored when ``steps`` is set)."""
    steps: int | None = None
    """Train for exactly this many optimizer steps instead of ``epochs``."""
    eval_every: int | None = None
    """Also validate every this many steps (validation always runs at each epoch's end)."""
    log_every: int = 10
    """Steps per averaged training row in metrics.csv."""
    seed: int = 0
    """Seeds the initial weights, the data order, augmentation, z samples and dropout."""
    doodles_train: int = 20000
    """``--data shapes``: number of generated training doodles."""
    doodles_valid: int | None = None
    """``--data shapes``: validation doodles (None: 5 % of doodles_train, at least 10)."""
    doodles_test: int | None = None
    """``--data shapes``: test doodles (None: as many as validation)."""
    float16: bool = False
    """Store the saved model weights at half precision (the embedded default does)."""

    def __post_init__(self) -> None:
        positive_ints = ("batch_size", "epochs", "log_every", "length_pool")
        for name in positive_ints:
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise InputError(
                    f"--{name.replace('_', '-')} must be a positive integer, got {value!r}"
                )
        for name in ("steps", "eval_every"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, int) or value < 1):
                raise InputError(
                    f"--{name.replace('_', '-')} must be a positive integer, got {value!r}"
                )
        for name in ("learning_rate", "grad_clip", "offset_limit"):
            if not getattr(self, name) > 0:
                raise InputError(
                    f"--{name.replace('_', '-')} must be positive, got {getattr(self, name)!r}"
                )
        for name in ("decay_rate", "kl_decay_rate"):
            if not 0 < getattr(self, name) <= 1:
                raise InputError(f"{name} must be in (0, 1], got {getattr(self, name)!r}")
        for name in ("random_scale_factor", "augment_stroke_prob"):
            if not 0 <= getattr(self, name) < 1:
                raise InputError(f"{name} must be in [0, 1), got {getattr(self, name)!r}")
        if min(self.kl_weight, self.kl_weight_start, self.kl_tolerance, self.min_learning_rate) < 0:
            raise InputError("KL weights, kl_tolerance and min_learning_rate must be >= 0")
        if (
            self.doodles_train < 1
            or (self.doodles_valid is not None and self.doodles_valid < 1)
            or (self.doodles_test is not None and self.doodles_test < 0)
        ):
            raise InputError("doodle counts must be positive (test may be 0)")

    @property
    def doodle_counts(self) -> tuple[int, int, int]:
        """(train, valid, test) sizes of the generated doodle set."""
        valid = self.doodles_valid
        if valid is None:
            valid = max(10, self.doodles_train // 20)
        test = valid if self.doodles_test is None else self.doodles_test
        return self.doodles_train, valid, test

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PretrainConfig:
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})


def learning_rate(cfg: PretrainConfig, step: int) -> float:
    """lr_t = (lr − lr_min)·decay^t + lr_min (magenta)."""
    return (
        cfg.learning_rate - cfg.min_learning_rate
    ) * cfg.decay_rate**step + cfg.min_learning_rate


def kl_weight(cfg: PretrainConfig, step: int) -> float:
    """w_t = w − (w − w_start)·R^t: Ha & Eck §3.3's annealing, in magenta's parametrisation."""
    return cfg.kl_weight - (cfg.kl_weight - cfg.kl_weight_start) * cfg.kl_decay_rate**step


# --------------------------------------------------------------------------- data


class Splits(NamedTuple):
    """Stroke-3 sketches per split (pixels, or model units after :func:`prepare`)."""

    train: Sketches
    valid: Sketches
    test: Sketches


def load_data(spec: str | Path, cfg: PretrainConfig | None = None) -> Splits:
    """Read ``spec``: ``shapes`` (generated doodles), a ``.npz`` or a ``.ndjson`` file.

    An ``.ndjson`` file has no splits: a permutation derived from ``cfg.seed`` sends 90 % of
    its drawings to train and 5 % each to valid and test.
    """
    cfg = cfg or PretrainConfig()
    text = str(spec)
    if text == SHAPES:
        from vinci_cli.sketch.doodles import doodle_dataset

        d = doodle_dataset(*cfg.doodle_counts, seed=cfg.seed)
        return Splits(
            *([np.asarray(s, dtype=np.float32) for s in d[k]] for k in ("train", "valid", "test"))
        )
    path = Path(text)
    suffix = path.suffix.lower()
    from vinci_cli.sketch import formats as vdata

    if suffix == ".npz":
        splits = vdata.load_npz(path)
        out = Splits(splits["train"], splits["valid"], splits["test"])
    elif suffix == ".ndjson":
        records = vdata.read_ndjson(path)
        order = np.random.default_rng([cfg.seed, 7]).permutation(len(records))
        sk = [np.asarray(records[i].strokes, dtype=np.float32) for i in order]
        n_hold = max(1, len(sk) // 20) if len(sk) >= 3 else 0
        out = Splits(sk[2 * n_hold :], sk[:n_hold] or sk[:1], sk[n_hold : 2 * n_hold])
    else:
        raise InputError(
            f"--data {text}: expected a .npz or .ndjson file, or '{SHAPES}' for Vinci's doodles"
        )
    if not out.train:
        raise DataFormatError(f"{path}: the training split holds no sketches")
    if not out.valid:
        raise DataFormatError(f"{path}: the validation split holds no sketches")
    return out


class Prepared(NamedTuple):
    """Data ready for training: normalised splits, the scale factor and N_max."""

    splits: Splits
    scale_factor: float
    max_len: int
    dropped: int


def prepare(splits: Splits, max_seq_len: int, offset_limit: float) -> Prepared:
    """Filter by length, clip offsets, normalise by the training set's scale factor.

    ``max_len`` (N_max, the padded length) is the longest kept sketch, as in magenta.
    """

    def keep(sketches: Sketches) -> Sketches:
        return [S.clip_offsets(s, offset_limit) for s in sketches if 0 < len(s) <= max_seq_len]

    kept = Splits(keep(splits.train), keep(splits.valid), keep(splits.test))
    dropped = sum(map(len, splits)) - sum(map(len, kept))
    if not kept.train or not kept.valid:
        raise DataFormatError(
            f"no training or validation sketch has 1..{max_seq_len} rows (--max-seq-len)"
        )
    scale = S.dataset_scale_factor(kept.train)
    norm = Splits(*([S.normalise(s, scale) for s in split] for split in kept))
    max_len = max(len(s) for split in kept for s in split)
    return Prepared(norm, scale, max_len, dropped)


def random_scale(
    sketch: NDArray[np.float32], factor: float, rng: np.random.Generator
) -> NDArray[np.float32]:
    """Scale x and y by independent factors uniform in [1 − factor, 1 + factor] (magenta)."""
    sx, sy = 1.0 + factor * (2.0 * rng.random(2) - 1.0)
    out = np.array(sketch, dtype=np.float32, copy=True)
    out[:, 0] *= np.float32(sx)
    out[:, 1] *= np.float32(sy)
    return out


def augment_strokes(
    sketch: NDArray[np.float32], prob: float, rng: np.random.Generator
) -> NDArray[np.float32]:
    """Drop points inside strokes with probability ``prob``, merging their offsets.

    magenta's ``augment_strokes``: a point may be dropped only when it and the previous row
    are pen-down and it is at least the third point of its stroke, so stroke ends survive
    and the drawing keeps its shape.
    """
    s3 = S.as_stroke3(sketch)
    if prob <= 0 or len(s3) < 3:
        return s3
    u = rng.random(len(s3))
    rows: list[list[float]] = []
    prev_lift, count = 1.0, 0
    for i, (dx, dy, lift) in enumerate(s3.tolist()):
        count = 0 if (lift == 1 or prev_lift == 1) else count + 1
        if lift == 0 and prev_lift == 0 and count > 2 and u[i] < prob:
            rows[-1][0] += dx
            rows[-1][1] += dy
        else:
            rows.append([dx, dy, lift])
            prev_lift = lift
    return np.asarray(rows, dtype=np.float32)


class Batch(NamedTuple):
    """A padded stroke-5 batch of targets and the real lengths (rows before the end)."""

    x5: NDArray[np.float32]
    lengths: NDArray[np.int64]


def pad_batch(sketches: Sequence[NDArray[np.float32]], max_len: int) -> Batch:
    """Stroke-5 ``(B, max_len, 5)``: each sketch's rows, then end tokens ``(0,0,0,0,1)``."""
    x5 = np.zeros((len(sketches), max_len, 5), dtype=np.float32)
    x5[:, :, 4] = 1.0
    lengths = np.zeros(len(sketches), dtype=np.int64)
    for i, s in enumerate(sketches):
        n = len(s)
        if n > max_len:
            raise ValueError(f"sketch {i} has {n} rows, more than max_len={max_len}")
        x5[i, :n] = S.stroke3_to_stroke5(s, end=False)
        lengths[i] = n
    return Batch(x5, lengths)


def make_batch(
    sketches: Sketches,
    indices: Sequence[int],
    max_len: int,
    cfg: PretrainConfig,
    rng: np.random.Generator | None,
) -> Batch:
    """Augmented (``rng`` given) or plain (``rng`` None) padded batch of ``indices``."""
    chosen = []
    for i in indices:
        s = sketches[int(i)]
        if rng is not None:
            s = random_scale(s, cfg.random_scale_factor, rng)
            s = augment_strokes(s, cfg.augment_stroke_prob, rng)
        chosen.append(s)
    # Pad to the batch's own longest sketch + one end token (never beyond N_max); the
    # loss is rescaled to N_max by :func:`batch_losses`.
    return pad_batch(chosen, min(max_len, max(len(c) for c in chosen) + 1))


def batch_losses(
    model: SketchRNN,
    batch: Batch,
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
    out = model.losses(x5, lengths, generator)
    k = x5.shape[1] / n_max
    return Losses(out.recon * k, out.kl, out.offset * k, out.pen * k)


def steps_per_epoch(n_train: int, batch_size: int) -> int:
    """Full batches per epoch (a short last batch is dropped; a tiny set gives one batch)."""
    return max(1, n_train // batch_size)


def epoch_batches(
    seed: int, epoch: int, lengths: NDArray[np.int64], batch_size: int, pool: int
) -> list[NDArray[np.int64]]:
    """The batches of ``epoch``, derived from ``(seed, epoch)`` only.

    A permutation of the training set is cut into pools of ``pool`` batches; each pool is
    sorted by sketch length and cut into batches, and the batches are shuffled.
    """
    n = len(lengths)
    rng = np.random.default_rng([seed, 1, epoch])
    order = rng.permutation(n)[: steps_per_epoch(n, batch_size) * batch_size]
    batches: list[NDArray[np.int64]] = []
    chunk = batch_size * pool
    for lo in range(0, len(order), chunk):
        part = order[lo : lo + chunk]
        part = part[np.argsort(lengths[part], kind="stable")]
        batches += [part[k : k + batch_size] for k in range(0, len(part), batch_size)]
    return [batches[k] for k in rng.permutation(len(batches))]


# --------------------------------------------------------------------------- run


class StepInfo(NamedTuple):
    """What the progress display gets after each step (and each validation)."""

    step: int
    total_steps: int
    epoch: int
    loss: float
    recon: float
    kl: float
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


METRIC_FIELDS = (
    "step",
    "epoch",
    "split",
    "loss",
    "recon",
    "kl",
    "offset",
    "pen",
    "nll",
    "lr",
    "kl_weight",
    "wall_s",
)


def _tensors(batch: Batch, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    return (torch.from_numpy(batch.x5).to(device), torch.from_numpy(batch.lengths).to(device))


@torch.no_grad()
def evaluate(
    model: SketchRNN,
    sketches: Sketches,
    max_len: int,
    cfg: PretrainConfig,
    step: int,
    device: torch.device,
    pixels: Sketches | None = None,
) -> dict[str, float]:
    """Validation: mean recon, KL and weighted loss over ``sketches`` (no augmentation),
    and the per-step pixel NLL of ``vinci score`` on ``pixels`` (the same sketches in
    pixels) when given. z is sampled with a generator fixed by ``cfg.seed``."""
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
            model, make_batch(sketches, idx, max_len, cfg, None), max_len, device, gen
        )
        for key in totals:
            totals[key] += float(getattr(out, key)) * len(idx)
    result = {k: v / n for k, v in totals.items()}
    w = kl_weight(cfg, step)
    result["loss"] = result["recon"] + w * max(result["kl"], cfg.kl_tolerance)
    if not model.config.conditional:
        result["loss"] = result["recon"]
    if pixels is not None:
        from vinci_cli.model.sketch_rnn import sketch_nll

        result["nll"] = float(np.mean(sketch_nll(model, list(pixels))))
    model.train(was_training)
    return result


def _build_model(config: SketchRNNConfig, seed: int) -> SketchRNN:
    """A fresh model whose initial weights are fixed by ``seed``."""
    return SketchRNN(config, generator=torch_generator(derive_seed(seed, 5, 0)))


def _save_torch(path: Path, obj: Any) -> None:
    buf = io.BytesIO()
    torch.save(obj, buf)
    fileio.write_bytes(path, buf.getvalue())


def _write_metrics(path: Path, rows: list[dict[str, Any]]) -> None:
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=METRIC_FIELDS, extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in METRIC_FIELDS})
    fileio.write_text(path, out.getvalue())


def plot_curves(path: Path, rows: list[dict[str, Any]]) -> None:
    """Loss curves (train loss/recon, validation recon and NLL) as a PNG, atomically."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 4.5), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
    train = [r for r in rows if r["split"] == "train"]
    valid = [r for r in rows if r["split"] == "valid"]
    if train:
        ax.plot([r["step"] for r in train], [r["loss"] for r in train], lw=1, label="train loss")
        ax.plot(
            [r["step"] for r in train], [r["recon"] for r in train], lw=1, label="train recon $L_R$"
        )
    if valid:
        ax.plot(
            [r["step"] for r in valid],
            [r["recon"] for r in valid],
            "o-",
            ms=3,
            label="valid recon $L_R$",
        )
        if any(r.get("nll") is not None for r in valid):
            ax2 = ax.twinx()
            ax2.plot(
                [r["step"] for r in valid],
                [r.get("nll") for r in valid],
                "s--",
                ms=3,
                color="tab:red",
                label="valid NLL / step (pixels)",
            )
            ax2.set_ylabel("valid NLL per step (pixel units)")
            ax2.legend(loc="upper center", fontsize=8)
    ax.set_xlabel("step")
    ax.set_ylabel("loss (model units)")
    ax.set_title("Sketch-RNN pre-training")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    fileio.write_bytes(path, buf.getvalue())


class Pretrainer:
    """One pre-training run in ``out_dir``: build or resume, train, checkpoint."""

    def __init__(
        self,
        out_dir: str | Path,
        data: str | Path,
        cfg: PretrainConfig,
        model_config: SketchRNNConfig,
        device: torch.device,
        splits: Splits | None = None,
    ) -> None:
        self.out_dir = Path(out_dir)
        self.data = str(data)
        self.cfg = cfg
        self.device = device
        raw = splits if splits is not None else load_data(data, cfg)
        prep = prepare(raw, model_config.max_seq_len, cfg.offset_limit)
        self.prep = prep
        # The valid split in pixels (clipped and filtered) for the vinci-score NLL.
        self.valid_pixels = [S.denormalise(s, prep.scale_factor) for s in prep.splits.valid]
        self.requested_config = model_config
        self.model_config = replace(
            model_config, scale_factor=prep.scale_factor, max_seq_len=prep.max_len
        )
        self.model = _build_model(self.model_config, cfg.seed).to(device)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=cfg.learning_rate)
        self.step = 0
        self.rows: list[dict[str, Any]] = []
        self.elapsed = 0.0
        self.last_valid: dict[str, float] = {}
        self.last_train: dict[str, float] = {}
        self.train_lengths = np.array([len(t) for t in prep.splits.train], dtype=np.int64)
        self._epoch: tuple[int, list[NDArray[np.int64]]] | None = None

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
        settings_path, trainer_path = out / SETTINGS_FILE, out / TRAINER_FILE
        if not settings_path.is_file() or not trainer_path.is_file():
            raise InputError(
                f"--resume: {out} holds no pre-training checkpoint "
                f"({SETTINGS_FILE} and {TRAINER_FILE})"
            )
        try:
            settings = json.loads(settings_path.read_text(encoding="utf-8"))
            cfg = PretrainConfig.from_dict(settings["pretrain"])
            model_cfg = SketchRNNConfig.from_dict(settings["model_request"])
            data = settings["data"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise InputError(f"--resume: {settings_path} is unreadable ({exc})") from None
        if epochs is not None:
            cfg = replace(cfg, epochs=epochs, steps=None)
        if steps is not None:
            cfg = replace(cfg, steps=steps)
        run = cls(out, data, cfg, model_cfg, device, splits=splits)
        try:
            state = torch.load(trainer_path, map_location=device, weights_only=False)
            saved = SketchRNN.load(out, device=device)
        except Exception as exc:  # a damaged checkpoint: say which file, not a traceback
            raise InputError(f"--resume: cannot read the checkpoint in {out} ({exc})") from None
        if saved.config != run.model_config:
            raise InputError(f"--resume: {out}'s model does not match its data and settings")
        run.model.load_state_dict(state["model"])
        run.optimizer.load_state_dict(state["optimizer"])
        run.step = int(state["step"])
        run.rows = list(state["rows"])
        run.elapsed = float(state["elapsed"])
        run.last_valid = dict(state.get("last_valid") or {})
        train_rows = [r for r in run.rows if r["split"] == "train"]
        run.last_train = dict(train_rows[-1]) if train_rows else {}
        return run

    def save(self) -> None:
        """Checkpoint everything (atomic files; the model's config.json is written last)."""
        self.out_dir.mkdir(parents=True, exist_ok=True)
        fileio.write_json(
            self.out_dir / SETTINGS_FILE,
            {
                "data": self.data,
                "pretrain": asdict(self.cfg),
                "model_request": self.requested_config.to_dict(),
                "scale_factor": self.prep.scale_factor,
                "n_train": len(self.prep.splits.train),
                "dropped": self.prep.dropped,
            },
        )
        # Full-precision weights in the trainer state make resume exact under float16 storage.
        _save_torch(
            self.out_dir / TRAINER_FILE,
            {
                "model": {k: v.detach().cpu() for k, v in self.model.state_dict().items()},
                "optimizer": self.optimizer.state_dict(),
                "step": self.step,
                "rows": self.rows,
                "elapsed": self.elapsed,
                "last_valid": self.last_valid,
            },
        )
        _write_metrics(self.out_dir / METRICS_FILE, self.rows)
        plot_curves(self.out_dir / CURVE_FILE, self.rows)
        self.model.save(
            self.out_dir,
            float16=self.cfg.float16,
            metadata={
                "source": f"vinci pretrain --data {self.data}",
                "step": self.step,
                "valid": self.last_valid,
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
        batch = make_batch(train, idx, self.prep.max_len, cfg, rng)
        gen = torch.Generator(device=self.device)
        gen.manual_seed(derive_seed(cfg.seed, 4, step))
        lr, w = learning_rate(cfg, step), kl_weight(cfg, step)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        self.model.train()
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
        torch.nn.utils.clip_grad_value_(self.model.parameters(), cfg.grad_clip)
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
        """Train to ``total_steps``; Ctrl-C checkpoints and returns ``interrupted=True``."""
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
                    last, nan = self.last_train, float("nan")
                    on_step(
                        StepInfo(
                            self.step,
                            total,
                            self.step // per,
                            last.get("loss", nan),
                            last.get("recon", nan),
                            last.get("kl", nan),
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
    data: str | Path,
    cfg: PretrainConfig | None = None,
    model_config: SketchRNNConfig | None = None,
    device: str | torch.device = "cpu",
    on_step: Callable[[StepInfo], None] | None = None,
    splits: Splits | None = None,
) -> PretrainResult:
    """Train a new Sketch-RNN on ``data`` into ``out_dir``."""
    run = Pretrainer(
        out_dir,
        data,
        cfg or PretrainConfig(),
        model_config or SketchRNNConfig(),
        torch.device(device),
        splits=splits,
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
