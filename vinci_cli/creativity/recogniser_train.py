"""Training of the raster recogniser (:mod:`vinci_cli.creativity.recogniser`).

Data (docs/recogniser.md):

* **classes**: the train split of a labelled set of teacher samples
  (:mod:`vinci_cli.sketch.labelled`), ``per_class`` a class per epoch, each augmented afresh
  (random aspect, rotation, dropout of whole strokes, truncation to the first 65–100 %).
* **"none"**: human Quick, Draw! drawings of the *training* negative classes (every one, each
  epoch, augmented), seeded random scribbles, and partial drawings (the first 10–35 % of the
  rows of a teacher sample). With ``none_classes`` each negative class is its own output
  (and the scribbles and partials one more); their probabilities are summed into "none".

The negative classes are the ``.ndjson`` files of ``--negatives`` that are not one of the
model classes; a permutation seeded by ``split_seed`` holds ``held_out`` of them out of
everything (the benchmark's test set), the next ``valid_classes`` are validation negatives,
the rest are trained on.

After the last epoch one temperature ``T`` is fitted on the validation split (teacher valid
samples, validation negatives, scribbles and partials): the ``T`` that minimises the NLL of
``softmax(logits / T)`` (Guo et al. 2017). The recognition threshold is then the ``t`` in
``0.00, 0.01, …, 0.99`` that maximises the balanced accuracy ``½ (share of validation
teacher samples recognised as their own class) + ½ (share of validation human negatives not
recognised)``, the smallest such ``t`` on ties.

Every random draw comes from a generator seeded by :func:`vinci_cli.seeding.derive_seed` of
the run's seed, a stream and the epoch, so an epoch depends only on the weights it starts
from: a checkpoint at each epoch end (written atomically) lets ``resume`` continue exactly.
"""

from __future__ import annotations

import copy
import io
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from vinci_cli import fileio, folders
from vinci_cli.creativity.recogniser import (
    NONE,
    NetConfig,
    Recogniser,
    RecogniserNet,
    init_weights,
    input_raster,
    log_softmax_t,
    softmax_t,
)
from vinci_cli.creativity.recogniser_augment import Augment, augment, partial, scribble
from vinci_cli.creativity.sequence_net import SequenceConfig, SequenceNet, collate, input_sequence
from vinci_cli.device import keep_freed_memory
from vinci_cli.errors import DataFormatError, InputError, TrainingError
from vinci_cli.precision import autocast, check_precision
from vinci_cli.seeding import derive_seed, make_rng, torch_generator
from vinci_cli.sketch.formats import read_ndjson
from vinci_cli.sketch.labelled import LabelledSet, load_labelled, merge_labelled
from vinci_cli.sketch.strokes import stroke3_to_polylines

CHECKPOINT = "checkpoint.pt"
CHECKPOINT_FORMAT = "vinci-recogniser-checkpoint"
# random streams (the second key of derive_seed)
_SPLIT, _INIT, _EPOCH, _DROPOUT, _VALID = 1, 2, 3, 4, 5
# item kinds of a batch
POSITIVE, HUMAN, PARTIAL, SCRIBBLE = 0, 1, 2, 3
NETWORKS = ("cnn", "sequence")
"""The networks a training can fit (:attr:`TrainConfig.network`)."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything that decides a recogniser training (two equal configs train equal nets)."""

    epochs: int = 9
    """Passes; each draws fresh augmentations."""
    per_class: int = 1000
    """Teacher samples of each class per epoch (drawn without replacement when possible)."""
    scribbles: int = 2000
    """Random scribbles ("none") per epoch."""
    partials: int = 2000
    """Partial teacher drawings ("none") per epoch."""
    jitter_scribbles: bool = False
    """A quarter of the scribbles are jittery random walks, an untrained agent's strokes
    (:func:`scribble`); off by default so the recognisers trained before it repeat."""
    batch_size: int = 128
    """Drawings per Adam step."""
    lr: float = 2e-3
    """Adam's learning rate at the first epoch; it follows a half cosine to 5 % at the last."""
    seed: int = 0
    """Seed of the weights, the augmentations, the draws and the dropout."""
    split_seed: int = 0
    """Seed of the permutation that holds negative classes out (kept apart from ``seed``
    so that every training holds out the same classes)."""
    held_out: int = 60
    """Negative classes never trained or validated on (the benchmark's test set)."""
    valid_classes: int = 20
    """Negative classes used only for validation (temperature and threshold)."""
    valid_extra: int = 300
    """Scribbles and partial drawings each in the validation split."""
    none_weight: float = 1.0
    """Weight of the "none" class in the training loss (the classes weigh 1); below 1 makes
    "none" a less easy answer."""
    balance_sources: bool = False
    """Draw each class's ``per_class`` samples of an epoch equally from each ``--data`` file
    (e.g. each sampling temperature) instead of uniformly from their union, where the
    largest file (the τ 1 samples) would give most of them; the cleaner low-τ drawings are
    closer to what people draw."""
    none_classes: bool = False
    """Give each training negative class its own output (one more for the scribbles and
    partial drawings), summed into "none" in use. With one "none" output, every human
    drawing the net sees is "none", so clean human strokes themselves become evidence of
    "none"; telling 240 human classes apart instead makes it learn what tells drawings of
    things apart. Off by default so the recognisers trained before it repeat."""
    human_repeats: int = 1
    """How many times each human drawing of the training negative classes enters an epoch
    (each time augmented afresh). At 1 they are about an eighth of an epoch beside 1,500
    teacher samples a class; more makes the features learnt from people's strokes weigh
    more against those learnt from the teachers'. 1 is the recognisers trained before it."""
    ema: float = 0.0
    """Decay of an exponential moving average of the weights (Polyak averaging, e.g. 0.999:
    a horizon of about 1,000 Adam steps), which validation, calibration and the saved net
    then use instead of the last weights; an average of nearby weights is often steadier
    on data unlike the training data. 0 keeps the last weights (the recognisers trained
    before it repeat)."""
    label_smoothing: float = 0.0
    """Label smoothing (Szegedy et al. 2016): the target puts ``1 - ε`` on the drawing's
    output and spreads ``ε`` evenly over all outputs (torch's ``label_smoothing``; with
    ``none_classes`` most of it lands on the "none" outputs). It keeps the net from growing
    certain of the teacher samples it fits, which is what the human drawings are unlike.
    0 is the recognisers trained before it."""
    precision: str = "fp32"
    """Arithmetic of the training steps (:mod:`vinci_cli.precision`): ``fp32``, or ``bf16``
    — the convolutions and layers in bfloat16 under autocast, the loss, the weights, Adam
    and the moving average in fp32; validation and calibration run in fp32 either way.
    fp32 is the recognisers trained before it."""
    grad_clip: float = 0.0
    """Largest norm of a step's gradient (0: no clipping, the CNNs trained before it); an
    LSTM's gradients can spike, so the sequence net is trained with 1."""
    network: str = "cnn"
    """Which network: ``cnn`` (the raster CNN, :attr:`net`) or ``sequence`` (the
    stroke-sequence net, :attr:`sequence`, :mod:`vinci_cli.creativity.sequence_net`)."""
    augment: Augment = field(default_factory=Augment)
    """The augmentation of the training drawings."""
    net: NetConfig = field(default_factory=NetConfig)
    """The CNN's shape and input raster."""
    sequence: SequenceConfig = field(default_factory=SequenceConfig)
    """The sequence net's shape and input."""

    def __post_init__(self) -> None:
        for name in ("epochs", "per_class", "batch_size", "human_repeats"):
            if getattr(self, name) < 1:
                raise InputError(f"{name} must be at least 1, got {getattr(self, name)}")
        for name in ("scribbles", "partials", "held_out", "valid_classes", "valid_extra"):
            if getattr(self, name) < 0:
                raise InputError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise InputError(f"lr must be a positive number, got {self.lr}")
        if not (math.isfinite(self.none_weight) and self.none_weight > 0):
            raise InputError(f"none_weight must be a positive number, got {self.none_weight}")
        if not (math.isfinite(self.label_smoothing) and 0.0 <= self.label_smoothing < 1.0):
            raise InputError(f"label_smoothing must be in [0, 1), got {self.label_smoothing}")
        if not 0.0 <= self.ema < 1.0:
            raise InputError(f"ema must be a decay in [0, 1), got {self.ema}")
        if not (math.isfinite(self.grad_clip) and self.grad_clip >= 0):
            raise InputError(f"grad_clip must be >= 0, got {self.grad_clip}")
        if self.network not in NETWORKS:
            raise InputError(f"network must be one of {', '.join(NETWORKS)}, got "
                             f"{self.network!r}")
        check_precision(self.precision)

    def to_json(self) -> dict[str, Any]:
        doc = asdict(self)
        doc["net"]["channels"] = list(doc["net"]["channels"])
        doc["augment"]["partial"] = list(doc["augment"]["partial"])
        doc["sequence"]["channels"] = list(doc["sequence"]["channels"])
        return doc

    def build_net(self, n_out: int) -> RecogniserNet | SequenceNet:
        """The untrained network this training fits."""
        if self.network == "sequence":
            return SequenceNet(self.sequence, n_out)
        return RecogniserNet(self.net, n_out)

    def encode(self, lines: Sequence[NDArray[np.floating]]) -> NDArray[np.float32]:
        """The network's input for one drawing's absolute polylines."""
        if self.network == "sequence":
            return input_sequence(lines, self.sequence)
        return input_raster(lines, self.net)

    def stack(self, inputs: Sequence[NDArray[np.float32]]) -> NDArray[np.float32]:
        """A batch of :meth:`encode`'s inputs (rows padded to the longest)."""
        return collate(inputs) if self.network == "sequence" else np.stack(inputs)


@dataclass(frozen=True)
class NegativeSplit:
    """The negative ("none") classes: trained on, validation only, and held out."""

    train: tuple[str, ...]
    valid: tuple[str, ...]
    held_out: tuple[str, ...]


@dataclass(frozen=True)
class Negatives:
    """Human drawings of the training and validation negative classes."""

    split: NegativeSplit
    train: list[NDArray[np.float32]]
    valid: list[NDArray[np.float32]]
    train_class: NDArray[np.int64] | None = None
    """Index into ``split.train`` of each training drawing's class."""


@dataclass(frozen=True)
class Progress:
    """What the training reports: after each batch (``valid`` None) and each epoch end."""

    epoch: int
    epochs: int
    batch: int
    batches: int
    loss: float
    valid: dict[str, float] | None = None


# ----------------------------------------------------------------------------- data


def quickdraw_name(model_class: str) -> str:
    """The Quick, Draw! file stem of a model class (``diving_board`` → ``diving board``;
    ``antyoga`` → ``yoga``, the one class the sketch-rnn models renamed)."""
    return "yoga" if model_class == "antyoga" else model_class.replace("_", " ")


def negative_split(folder: str | Path, classes: Sequence[str], held_out: int = 60,
                   valid: int = 20, seed: int = 0) -> NegativeSplit:
    """Split the ``.ndjson`` classes of ``folder`` that are not model ``classes``."""
    d = Path(folder)
    if not d.is_dir():
        raise InputError(f"--negatives {d}: no such folder")
    taken = {quickdraw_name(c) for c in classes}
    names = sorted(p.stem for p in d.glob("*.ndjson") if p.stem not in taken)
    if len(names) < held_out + valid + 1:
        raise InputError(f"--negatives {d}: {len(names)} negative classes, need more than "
                         f"{held_out} held out + {valid} validation")
    perm = make_rng(derive_seed(seed, _SPLIT)).permutation(len(names))
    pick = [names[i] for i in perm]
    return NegativeSplit(tuple(sorted(pick[valid + held_out:])),
                         tuple(sorted(pick[held_out:held_out + valid])),
                         tuple(sorted(pick[:held_out])))


def read_classes(folder: str | Path, names: Sequence[str]) -> list[NDArray[np.float32]]:
    """Every drawing of the ``names`` ``.ndjson`` files of ``folder`` (in name order)."""
    return read_labelled_classes(folder, names)[0]


def read_labelled_classes(folder: str | Path, names: Sequence[str]
                          ) -> tuple[list[NDArray[np.float32]], NDArray[np.int64]]:
    """Every drawing of the ``names`` ``.ndjson`` files of ``folder`` (in name order) and the
    index in ``names`` of each one's file."""
    out: list[NDArray[np.float32]] = []
    which: list[int] = []
    for j, name in enumerate(names):
        got = [r.strokes for r in read_ndjson(Path(folder) / f"{name}.ndjson")]
        out += got
        which += [j] * len(got)
    return out, np.array(which, dtype=np.int64)


def load_negatives(folder: str | Path, classes: Sequence[str], config: TrainConfig) -> Negatives:
    split = negative_split(folder, classes, config.held_out, config.valid_classes,
                           config.split_seed)
    train, which = read_labelled_classes(folder, split.train)
    return Negatives(split, train, read_classes(folder, split.valid), which)


def none_outputs(config: TrainConfig, negatives: Negatives) -> int:
    """How many outputs sum to "none": 1, or with ``none_classes`` one for the scribbles and
    partials and one per training negative class."""
    return 1 + len(negatives.split.train) if config.none_classes else 1


# ----------------------------------------------------------------------------- calibration


def nll(logits: NDArray[np.floating], labels: NDArray[np.integer], temperature: float,
        n_classes: int | None = None) -> float:
    """Mean NLL of ``labels`` under ``softmax(logits / temperature)``; with ``n_classes``,
    label ``n_classes`` is "none", the sum of the probabilities of every output after the
    classes (log-sum-exp, so no probability underflows)."""
    logp = log_softmax_t(logits, temperature, n_classes)
    return float(-logp[np.arange(len(labels)), labels].mean())


def fit_temperature(logits: NDArray[np.floating], labels: NDArray[np.integer],
                    n_classes: int | None = None) -> float:
    """The temperature in ``[0.05, 20]`` minimising :func:`nll` (a log-spaced grid, then
    two finer grids around the best point; deterministic)."""
    lo, hi = math.log(0.05), math.log(20.0)
    best = 0.0
    for _ in range(3):
        grid = np.linspace(lo, hi, 81)
        scores = [nll(logits, labels, math.exp(g), n_classes) for g in grid]
        best = float(grid[int(np.argmin(scores))])
        width = (hi - lo) / 80 * 2
        lo, hi = best - width, best + width
    return math.exp(best)


def choose_threshold(probs: NDArray[np.floating], labels: NDArray[np.integer],
                     negative: NDArray[np.bool_], none_index: int) -> float:
    """The threshold rule of the module docstring: maximise ``½ (positives recognised as
    their class) + ½ (``negative`` items not recognised)`` over ``0.00 … 0.99``."""
    probs = np.asarray(probs)
    best_j, best_t = -1.0, 0.0
    pred, p = probs.argmax(axis=1), probs.max(axis=1)
    pos = labels != none_index
    for t in np.round(np.arange(0, 1, 0.01), 2):
        rec = (pred != none_index) & (p >= t)
        hit = float((rec & (pred == labels))[pos].mean()) if pos.any() else 0.0
        rej = float((~rec)[negative].mean()) if negative.any() else 0.0
        j = 0.5 * (hit + rej)
        if j > best_j + 1e-12:
            best_j, best_t = j, float(t)
    return best_t


# ----------------------------------------------------------------------------- training


class _Items:
    """The drawings of one split by kind, and how each becomes the network's input."""

    def __init__(self, teacher: list[NDArray[np.float32]], human: list[NDArray[np.float32]],
                 config: TrainConfig) -> None:
        self.teacher, self.human, self.config = teacher, human, config

    def lines(self, kind: int, index: int, rng: np.random.Generator,
              train: bool) -> list[NDArray[np.float64]]:
        """The item's absolute polylines (augmented afresh when ``train``)."""
        aug = self.config.augment
        if kind == SCRIBBLE:
            return scribble(rng, self.config.jitter_scribbles)
        if kind == PARTIAL:
            return partial(self.teacher[index], rng, aug)
        s = self.teacher[index] if kind == POSITIVE else self.human[index]
        return augment(s, rng, aug) if train else stroke3_to_polylines(s)

    def input(self, kind: int, index: int, rng: np.random.Generator,
              train: bool) -> NDArray[np.float32]:
        return self.config.encode(self.lines(kind, index, rng, train))


def validation_lines(data: LabelledSet, neg: Negatives, config: TrainConfig
                     ) -> tuple[list[list[NDArray[np.float64]]], NDArray, NDArray]:
    """The fixed validation split as polylines, with labels and kinds (teacher valid, human,
    partial, scribble): the same items for every network and for
    :func:`~vinci_cli.creativity.recogniser_ensemble.combine`."""
    n_cls = len(data.classes)
    items = _Items(data.valid.sketches, neg.valid, config)
    rng = make_rng(derive_seed(config.seed, _VALID))
    plan = [(POSITIVE, i, int(c)) for i, c in enumerate(data.valid.labels)]
    plan += [(HUMAN, i, n_cls) for i in range(len(neg.valid))]
    if len(data.valid.sketches):
        plan += [(PARTIAL, int(i), n_cls)
                 for i in rng.integers(len(data.valid.sketches), size=config.valid_extra)]
    plan += [(SCRIBBLE, 0, n_cls)] * config.valid_extra
    lines = [items.lines(k, i, rng, False) for k, i, _ in plan]
    return lines, np.array([y for *_, y in plan]), np.array([k for k, *_ in plan])


def _validation(data: LabelledSet, neg: Negatives, config: TrainConfig):
    """Fixed validation inputs, labels and kinds (:func:`validation_lines`)."""
    lines, y, kinds = validation_lines(data, neg, config)
    return config.stack([config.encode(p) for p in lines]), y, kinds


def _draw(idx: NDArray[np.int64], n: int, rng: np.random.Generator) -> NDArray[np.int64]:
    """``n`` of ``idx``, without replacement when there are enough."""
    return rng.choice(idx, n, replace=len(idx) < n)


def _epoch_plan(data: LabelledSet, neg: Negatives, config: TrainConfig,
                rng: np.random.Generator,
                sources: Sequence[int] | None = None) -> list[tuple[int, int, int]]:
    """The epoch's items ``(kind, index, target output)`` in a random order; ``sources``
    are the train-split sizes of the merged ``--data`` files, in order (for
    ``balance_sources``)."""
    n_cls = len(data.classes)
    labels = np.asarray(data.train.labels)
    if sources is not None and sum(sources) != len(labels):
        raise DataFormatError(f"the sources' sizes {list(sources)} do not add up to the "
                              f"{len(labels)} teacher samples")
    if config.balance_sources and sources is None:
        raise DataFormatError("balance_sources needs the train-split size of each --data "
                              "file (sources)")
    balance = config.balance_sources and len(sources) > 1
    source = (np.searchsorted(np.cumsum(sources), np.arange(len(labels)), side="right")
              if balance else None)
    plan: list[tuple[int, int, int]] = []
    for c in range(n_cls):
        idx = np.flatnonzero(labels == c)
        if not len(idx):
            continue
        if source is None:
            pick = _draw(idx, config.per_class, rng)
        else:
            parts = [idx[source[idx] == k] for k in range(len(sources))]
            parts = [q for q in parts if len(q)]
            share = [config.per_class // len(parts) + (j < config.per_class % len(parts))
                     for j in range(len(parts))]
            pick = np.concatenate([_draw(q, n, rng) for q, n in zip(parts, share,
                                                                     strict=True)])
        plan += [(POSITIVE, int(i), c) for i in pick]
    if config.none_classes:
        if neg.train_class is None or len(neg.train_class) != len(neg.train):
            raise DataFormatError("none_classes needs the class of every negative drawing")
        plan += [(HUMAN, i, n_cls + 1 + int(j))
                 for i, j in enumerate(neg.train_class)] * config.human_repeats
    else:
        plan += [(HUMAN, i, n_cls) for i in range(len(neg.train))] * config.human_repeats
    plan += [(PARTIAL, int(i), n_cls)
             for i in rng.integers(len(labels), size=config.partials)]
    plan += [(SCRIBBLE, 0, n_cls)] * config.scribbles
    return [plan[int(j)] for j in rng.permutation(len(plan))]


@torch.no_grad()
def _logits(net: RecogniserNet | SequenceNet, x: NDArray[np.float32],
            device: torch.device) -> NDArray:
    net.eval()
    out = [net(torch.from_numpy(x[a:a + 512]).to(device)).float().cpu().numpy()
           for a in range(0, len(x), 512)]
    return np.concatenate(out)


def _metrics(logits: NDArray, y: NDArray, kinds: NDArray, n_cls: int) -> dict[str, float]:
    pred = softmax_t(logits, 1.0, n_cls).argmax(axis=1)
    pos, neg = kinds == POSITIVE, kinds != POSITIVE
    out = {"valid_nll": nll(logits, y, 1.0, n_cls),
           "valid_class_acc": float((pred[pos] == y[pos]).mean()) if pos.any() else 0.0,
           "valid_none_rate": float((pred[neg] == n_cls).mean()) if neg.any() else 0.0}
    human = kinds == HUMAN
    if human.any():
        out["valid_human_none_rate"] = float((pred[human] == n_cls).mean())
    return out


@torch.no_grad()
def ema_update(average: torch.nn.Module, net: torch.nn.Module, decay: float, step: int) -> None:
    """One step of the moving average of ``net``'s weights and BatchNorm statistics into
    ``average``: ``a ← d·a + (1 − d)·w`` with ``d = min(decay, (1 + t)/(10 + t))`` at update
    ``t`` (counted from 0), so the first updates are not pulled towards the initial weights
    (the warm-up of TensorFlow's ExponentialMovingAverage). Integer buffers (BatchNorm's
    batch count) are copied."""
    d = min(decay, (1 + step) / (10 + step))
    for a, w in zip(average.state_dict().values(), net.state_dict().values(), strict=True):
        if a.is_floating_point():
            a.mul_(d).add_(w, alpha=1.0 - d)
        else:
            a.copy_(w)


def _save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    buf = io.BytesIO()
    torch.save(state, buf)
    fileio.write_bytes(path, buf.getvalue())


def _lr(config: TrainConfig, epoch: int) -> float:
    frac = epoch / max(1, config.epochs - 1)
    return config.lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * frac)))


def _with_defaults(saved: dict[str, Any], defaults: dict[str, Any]) -> dict[str, Any]:
    """``saved`` with the fields added since it was written (at any depth) as their
    defaults."""
    out = {k: v for k, v in defaults.items() if k not in saved}
    for k, v in saved.items():
        d = defaults.get(k)
        out[k] = _with_defaults(v, d) if isinstance(v, dict) and isinstance(d, dict) else v
    return out


def train(data: LabelledSet, negatives: Negatives, out_dir: str | Path,
          config: TrainConfig | None = None, *, resume: bool = False,
          device: str | torch.device = "cpu", provenance: dict[str, Any] | None = None,
          on_progress: Callable[[Progress], None] | None = None,
          sources: Sequence[int] | None = None) -> Recogniser:
    """Train a recogniser into ``out_dir`` (checkpoint each epoch; model + config at the end)
    and return it. ``resume`` continues the checkpoint in ``out_dir`` exactly. ``sources``:
    the train-split sizes of the ``--data`` files merged into ``data``, in order (needed by
    ``balance_sources``)."""
    config = config or TrainConfig()
    dev = torch.device(device)
    if dev.type == "cpu":
        keep_freed_memory()  # 2–27 % a step (docs/benchmarks.md), as DDPG's loop does
    n_cls = len(data.classes)
    if not len(data.train.sketches):
        raise DataFormatError("the labelled set's train split is empty")
    with folders.writing(out_dir, folders.RECOGNISER_RUN, resume=resume, option="-o") as out:
        n_none = none_outputs(config, negatives)
        net = config.build_net(n_cls + n_none)
        init_weights(net, torch_generator(derive_seed(config.seed, _INIT)))
        net.to(dev)
        opt = torch.optim.Adam(net.parameters(), lr=config.lr)
        start, history, wall = 0, [], 0.0
        # the moving average of the weights (config.ema); the net in use when it is on
        average = copy.deepcopy(net) if config.ema > 0 else None
        if resume:
            ck_path = out / CHECKPOINT
            if not ck_path.is_file():
                raise InputError(f"-o {out}: no {CHECKPOINT} to resume")
            try:
                ck = torch.load(ck_path, map_location=dev, weights_only=True)
            except Exception as exc:  # torch raises many kinds on a bad file
                raise InputError(f"{ck_path}: not a readable checkpoint ({exc})") from None
            saved = dict(ck.get("config") or {})
            # fields added since a checkpoint was written read as their defaults
            saved = _with_defaults(saved, TrainConfig().to_json())
            if ck.get("format") != CHECKPOINT_FORMAT or saved != config.to_json():
                raise InputError(f"{ck_path}: was written by a different training "
                                 "configuration; resume with the same options")
            net.load_state_dict(ck["net"])
            opt.load_state_dict(ck["opt"])
            start, history, wall = int(ck["epoch"]), list(ck["history"]), float(ck["wall_s"])
            if average is not None:
                average.load_state_dict(ck["ema"])
        xv, yv, kv = _validation(data, negatives, config)
        items = _Items(data.train.sketches, negatives.train, config)
        bs = config.batch_size
        used = average if average is not None else net
        weight = torch.ones(n_cls + n_none, device=dev)
        weight[n_cls:] = config.none_weight
        for epoch in range(start, config.epochs):
            t0 = time.perf_counter()
            rng = make_rng(derive_seed(config.seed, _EPOCH, epoch))
            gen = torch_generator(derive_seed(config.seed, _DROPOUT, epoch), dev)
            for g in opt.param_groups:
                g["lr"] = _lr(config, epoch)
            plan = _epoch_plan(data, negatives, config, rng, sources)
            batches = math.ceil(len(plan) / bs)
            net.train()
            total = 0.0
            for b in range(batches):
                part = plan[b * bs:(b + 1) * bs]
                x = config.stack([items.input(k, i, rng, True) for k, i, _ in part])
                y = torch.tensor([c for *_, c in part], device=dev)
                with autocast(dev, config.precision):
                    logits = net(torch.from_numpy(x).to(dev), gen)
                loss = torch.nn.functional.cross_entropy(
                    logits.float(), y,
                    weight=None if config.none_weight == 1.0 else weight,
                    label_smoothing=config.label_smoothing)
                if not torch.isfinite(loss):
                    raise TrainingError(f"epoch {epoch + 1}, batch {b + 1}: the loss is {loss}")
                opt.zero_grad(set_to_none=True)
                loss.backward()
                if config.grad_clip > 0:
                    torch.nn.utils.clip_grad_norm_(net.parameters(), config.grad_clip)
                opt.step()
                if average is not None:
                    ema_update(average, net, config.ema, epoch * batches + b)
                total += loss.item()
                if on_progress:
                    on_progress(Progress(epoch + 1, config.epochs, b + 1, batches, loss.item()))
            stats = {"epoch": epoch + 1, "train_loss": total / batches,
                     **_metrics(_logits(used, xv, dev), yv, kv, n_cls)}
            wall += time.perf_counter() - t0
            history.append(stats)
            _save_checkpoint(out / CHECKPOINT, {
                "format": CHECKPOINT_FORMAT, "config": config.to_json(), "epoch": epoch + 1,
                "net": net.state_dict(), "opt": opt.state_dict(), "history": history,
                "wall_s": wall,
                **({"ema": average.state_dict()} if average is not None else {})})
            if on_progress:
                on_progress(Progress(epoch + 1, config.epochs, batches, batches,
                                     stats["train_loss"], stats))
        logits = _logits(used, xv, dev)
        temperature = fit_temperature(logits, yv, n_cls)
        probs = softmax_t(logits, temperature, n_cls)
        threshold = choose_threshold(probs, yv, kv == HUMAN, n_cls)
        meta = {
            "held_out_negatives": list(negatives.split.held_out),
            "validation_negatives": list(negatives.split.valid),
            "training": {
                **(provenance or {}),
                "how": ("trained by `vinci recogniser train` on teacher Sketch-RNN samples of "
                        "the classes and human Quick, Draw! drawings of the training negative "
                        "classes (none of the held-out or validation ones), plus random "
                        "scribbles and partial teacher drawings as 'none'"),
                "config": config.to_json(),
                "train_negatives": len(negatives.split.train),
                "teacher_train_samples": len(data.train.sketches),
                "epochs_run": history[-1]["epoch"] if history else 0,
                "wall_s": round(wall, 1),
                "valid_nll_before_calibration": nll(logits, yv, 1.0, n_cls),
                "valid_nll_after_calibration": nll(logits, yv, temperature, n_cls),
                "none_outputs": (["scribbles and partial drawings", *negatives.split.train]
                                 if n_none > 1 else [NONE]),
                "history": history,
                "none_label": NONE,
            },
        }
        rec = Recogniser(used.cpu(), data.classes, temperature, threshold, meta,
                         none_outputs=n_none)
        rec.save(out)
        return rec


def load_teachers(data_paths: str | Path | Sequence[str | Path]) -> LabelledSet:
    """The labelled ``.npz`` files of teacher samples (one or several with the same
    classes), merged."""
    return load_teacher_sources(data_paths)[0]


def load_teacher_sources(data_paths: str | Path | Sequence[str | Path]
                         ) -> tuple[LabelledSet, tuple[int, ...]]:
    """:func:`load_teachers` and the train-split size of each file, in order."""
    paths = [Path(data_paths)] if isinstance(data_paths, str | Path) else [
        Path(p) for p in data_paths]
    if not paths:
        raise InputError("--data: give at least one labelled .npz")
    for p in paths:
        if not p.is_file():
            raise DataFormatError(f"--data {p}: no such file")
    sets = [load_labelled(p) for p in paths]
    return (merge_labelled(sets, [f"--data {p}" for p in paths]),
            tuple(len(s.train.sketches) for s in sets))


def provenance(data_paths: str | Path | Sequence[str | Path],
               negatives_dir: str | Path) -> dict[str, Any]:
    paths = [data_paths] if isinstance(data_paths, str | Path) else list(data_paths)
    return {"teachers": [Path(p).name for p in paths], "negatives": Path(negatives_dir).name}


def train_from_files(data_paths: str | Path | Sequence[str | Path], negatives_dir: str | Path,
                     out_dir: str | Path, config: TrainConfig | None = None,
                     **kwargs: Any) -> Recogniser:
    """:func:`train` on labelled ``.npz`` files of teacher samples and a Quick, Draw!
    folder."""
    config = config or TrainConfig()
    data, sources = load_teacher_sources(data_paths)
    neg = load_negatives(negatives_dir, data.classes, config)
    return train(data, neg, out_dir, config, provenance=provenance(data_paths, negatives_dir),
                 sources=sources, **kwargs)
