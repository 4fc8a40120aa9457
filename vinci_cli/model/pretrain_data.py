"""The pre-training data: splits, preparation, augmentation and batches (magenta's DataLoader).

Data are stroke-3 pixel sketches (a sketch-rnn ``.npz``, a Quick, Draw! ``.ndjson`` or
Vinci's own doodles, :mod:`vinci_cli.sketch.doodles`). As in magenta: sketches longer than
``max_seq_len`` rows are dropped, offsets are clipped to ±``offset_limit`` pixels and
divided by the training set's scale factor (the std of its offsets, stored in the model
config as ``scale_factor``); every batch is augmented (a random x/y scale and random
dropping of points inside strokes) and padded to stroke-5 with end tokens. The batches of
epoch ``e`` depend on ``(seed, e)`` only, so a resumed run sees the same data.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from vinci_cli.errors import DataFormatError, InputError
from vinci_cli.model.pretrain_config import PretrainConfig
from vinci_cli.sketch import formats as vdata
from vinci_cli.sketch import strokes as S
from vinci_cli.sketch.doodles import doodle_dataset
from vinci_cli.sketch.labelled import is_labelled_file, load_labelled, merge_labelled

SHAPES = "shapes"
"""The ``--data`` value that trains on Vinci's own procedural doodles."""

Sketches = list[NDArray[np.float32]]


class Splits(NamedTuple):
    """Stroke-3 sketches per split (pixels, or model units after :func:`prepare`), and for a
    labelled set (:mod:`vinci_cli.sketch.labelled`) the class of each sketch."""

    train: Sketches
    valid: Sketches
    test: Sketches
    labels: tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]] | None = None
    """Class indices per split (train, valid, test), or None for unlabelled data."""
    classes: tuple[str, ...] = ()
    """The class names ``labels`` index."""

    @property
    def sketches(self) -> tuple[Sketches, Sketches, Sketches]:
        return self.train, self.valid, self.test


def data_label(data: str | Sequence[str]) -> str:
    """The ``--data`` of a run as one string (several files joined by ``" --data "``)."""
    return data if isinstance(data, str) else " --data ".join(data)


def load_data(spec: str | Path | Sequence[str | Path], cfg: PretrainConfig | None = None
              ) -> Splits:
    """Read ``spec``: ``shapes`` (generated doodles), a ``.npz`` (a sketch-rnn data set or a
    labelled set, e.g. teacher samples from ``vinci pretrain-data``) or a ``.ndjson`` file;
    or a list of labelled sets with the same classes, merged split by split.

    An ``.ndjson`` file has no splits: a permutation derived from ``cfg.seed`` sends 90 % of
    its drawings to train and 5 % each to valid and test.
    """
    cfg = cfg or PretrainConfig()
    if not isinstance(spec, str | Path):
        specs = [Path(s) for s in spec]
        if len(specs) == 1:
            return load_data(specs[0], cfg)
        if not specs:
            raise InputError("--data: give at least one data set")
        for p in specs:
            if str(p) != SHAPES and not p.is_file():
                raise InputError(f"--data {p}: no such file")
            if not is_labelled_file(p):
                raise InputError(f"--data {p}: only labelled sets (vinci pretrain-data) can "
                                 "be given together")
        ls = merge_labelled([load_labelled(p) for p in specs], [f"--data {p}" for p in specs])
        return Splits(ls.train.sketches, ls.valid.sketches, ls.test.sketches,
                      (ls.train.labels, ls.valid.labels, ls.test.labels), ls.classes)
    text = str(spec)
    if text == SHAPES:
        d = doodle_dataset(*cfg.doodle_counts, seed=cfg.seed)
        return Splits(
            *([np.asarray(s, dtype=np.float32) for s in d[k]] for k in ("train", "valid", "test"))
        )
    path = Path(text)
    suffix = path.suffix.lower()
    if is_labelled_file(path):
        ls = load_labelled(path)
        out = Splits(ls.train.sketches, ls.valid.sketches, ls.test.sketches,
                     (ls.train.labels, ls.valid.labels, ls.test.labels), ls.classes)
    elif suffix == ".npz":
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


def prepare(splits: Splits, max_seq_len: int, offset_limit: float,
            scale_factor: float | None = None) -> Prepared:
    """Filter by length, clip offsets, normalise by the training set's scale factor (or by
    ``scale_factor``: a model trained further keeps the units its weights were learnt in).

    ``max_len`` (N_max, the padded length) is the longest kept sketch, as in magenta.
    """

    def keep(k: int) -> tuple[Sketches, NDArray[np.int64]]:
        sketches = splits.sketches[k]
        ok = [i for i, s in enumerate(sketches) if 0 < len(s) <= max_seq_len]
        labels = splits.labels[k][ok] if splits.labels is not None else np.zeros(len(ok), int)
        return [S.clip_offsets(sketches[i], offset_limit) for i in ok], labels

    parts = [keep(k) for k in range(3)]
    labels = tuple(p[1] for p in parts) if splits.labels is not None else None
    kept = Splits(*(p[0] for p in parts), labels, splits.classes)  # type: ignore[arg-type]
    dropped = sum(map(len, splits.sketches)) - sum(map(len, kept.sketches))
    if not kept.train or not kept.valid:
        raise DataFormatError(
            f"no training or validation sketch has 1..{max_seq_len} rows (--max-seq-len)"
        )
    scale = S.dataset_scale_factor(kept.train) if scale_factor is None else float(scale_factor)
    norm = Splits(*([S.normalise(s, scale) for s in split] for split in kept.sketches),
                  kept.labels, kept.classes)  # type: ignore[call-arg]
    max_len = max(len(s) for split in kept.sketches for s in split)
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


class SketchBatch(NamedTuple):
    """A padded stroke-5 batch of targets, the real lengths (rows before the end) and, for
    labelled data, each sketch's class."""

    x5: NDArray[np.float32]
    lengths: NDArray[np.int64]
    labels: NDArray[np.int64] | None = None


def pad_batch(sketches: Sequence[NDArray[np.float32]], max_len: int) -> SketchBatch:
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
    return SketchBatch(x5, lengths)


def make_batch(
    sketches: Sketches,
    indices: Sequence[int],
    max_len: int,
    cfg: PretrainConfig,
    rng: np.random.Generator | None,
    labels: NDArray[np.int64] | None = None,
) -> SketchBatch:
    """Augmented (``rng`` given) or plain (``rng`` None) padded batch of ``indices``
    (with their entries of ``labels``, when given)."""
    chosen = []
    for i in indices:
        s = sketches[int(i)]
        if rng is not None:
            s = random_scale(s, cfg.random_scale_factor, rng)
            s = augment_strokes(s, cfg.augment_stroke_prob, rng)
        chosen.append(s)
    # Pad to the batch's own longest sketch + one end token (never beyond N_max); the
    # loss is rescaled to N_max by :func:`vinci_cli.model.pretrain.batch_losses`.
    batch = pad_batch(chosen, min(max_len, max(len(c) for c in chosen) + 1))
    if labels is None:
        return batch
    return batch._replace(labels=np.asarray(labels)[np.asarray(indices, dtype=np.int64)])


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
