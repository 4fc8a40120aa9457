"""Distillation data: labelled samples of teacher Sketch-RNN decoders.

Knowledge distillation (Hinton et al. 2015) in its sequence form (Kim & Rush 2016): a
student is trained by maximum likelihood on sequences the teachers generate. Each teacher
is one class (a sketch-rnn-js ``.gen.json`` decoder, the class named after the file); its
samples at temperature τ = 1 are draws from the teacher's own distribution (sketch-rnn-js
sampling, :func:`vinci_cli.model.sampling.sample`), so a student that fits them fits the
teacher, and sampling the student at τ < 1 behaves as the teacher at the same τ. Samples
that reach the teacher's ``max_seq_len`` without an end token are unfinished and redrawn,
unless ``keep_unfinished``: then they end where the teacher's row budget ends them, as
sketch-rnn-js's own drawing loop does. Redrawing conditions the data on the teacher
finishing in time, which for a class it often does not finish (at τ 0.4 the lantern
teacher reaches its 140 rows in 67 % of its samples) leaves out most of what it draws.

The samples are stored as Quick, Draw!'s simplified files hold human drawings
(:func:`vinci_cli.sketch.strokes.quickdraw_style`: longer side 255 px, integer points, RDP
ε = 2): the teachers draw about 880 px across in about 110 rows, people's drawings in those
files (the test set, and what a person draws in the studio) are 255 px in about 65 rows, so
a student trained on the raw samples would meet human seeds at a third of the size it
knows. It also makes the sequences about 45 % shorter, which is as much faster to train.

Every class's samples derive from ``(seed, class index)`` only, so the same command makes
the same file whatever else runs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch

from vinci_cli.errors import InputError
from vinci_cli.model.classes import bind_class, bind_mean_class
from vinci_cli.model.sampling import sample
from vinci_cli.model.sketch_rnn import SketchRNN
from vinci_cli.model.sketch_rnn_js import read_gen_json
from vinci_cli.seeding import derive_seed, torch_generator
from vinci_cli.sketch.labelled import LabelledSet, LabelledSplit
from vinci_cli.sketch.strokes import quickdraw_style

TEACHER_SUFFIX = ".gen.json"


def class_name(path: Path) -> str:
    """A teacher's class: its file name without ``.gen.json`` (``diving_board``)."""
    return path.name[: -len(TEACHER_SUFFIX)]


def teacher_files(directory: str | Path) -> list[Path]:
    """The ``*.gen.json`` teachers of ``directory``, sorted by class name."""
    d = Path(directory)
    if not d.is_dir():
        raise InputError(f"--teachers {d}: no such folder")
    files = sorted(d.glob(f"*{TEACHER_SUFFIX}"), key=lambda p: class_name(p))
    if not files:
        raise InputError(f"--teachers {d}: holds no {TEACHER_SUFFIX} model")
    return files


def _draw(model, n: int, temperature: float, seed_of_round: Callable[[int], int], batch: int,
          guide: SketchRNN | None = None, guidance: float = 0.0,
          keep_unfinished: bool = False) -> list[np.ndarray]:
    """``n`` finished samples (each ended before ``max_seq_len``), or with
    ``keep_unfinished`` also those cut off at ``max_seq_len`` rows; round ``r`` of ``batch``
    draws is seeded by ``seed_of_round(r)``."""
    out: list[np.ndarray] = []
    limit = model.config.max_seq_len
    round_ = 0
    while len(out) < n:
        gen = torch_generator(seed_of_round(round_))
        got = sample(model, batch, temperature=temperature, max_len=limit, generator=gen,
                     guide=guide if guidance else None, guidance=guidance)
        out += [s for s in got if 1 < len(s) and (keep_unfinished or len(s) < limit)]
        round_ += 1
        if round_ > 50 + 4 * n // batch:
            name = model.metadata.get("name") or model.metadata.get("class")
            raise InputError(
                f"model {name}: too few finished samples at "
                f"--temperature {temperature:g} ({len(out)} of {round_ * batch} drawn ended "
                f"within its {limit} rows, {n} needed); a higher --temperature ends more")
    return out[:n]


def chosen_classes(classes: Sequence[str], only: Sequence[str] | None) -> list[int]:
    """The indices of ``only`` (all of ``classes`` when ``None``) in ``classes`` order; an
    unknown name raises :class:`InputError` listing the known ones."""
    if only is None:
        return list(range(len(classes)))
    unknown = [c for c in only if c not in classes]
    if unknown:
        raise InputError(f"--class {unknown[0]}: not one of the {len(classes)} classes "
                         f"({', '.join(classes)})")
    return [k for k, c in enumerate(classes) if c in only]


def teacher_samples(
    directory: str | Path,
    per_class: int,
    *,
    valid_per_class: int = 100,
    test_per_class: int = 0,
    temperature: float = 1.0,
    seed: int = 0,
    batch: int = 500,
    device: str | torch.device = "cpu",
    raw: bool = False,
    only: Sequence[str] | None = None,
    keep_unfinished: bool = False,
    on_class: Callable[[int, int, str], None] | None = None,
) -> LabelledSet:
    """Sample every teacher of ``directory``: ``per_class`` train, ``valid_per_class``
    validation and ``test_per_class`` test sketches per class (stroke-3, pixels).

    ``raw`` keeps the teachers' own scale and points instead of the Quick, Draw! style.
    ``only`` samples just these classes; the set still names every teacher's class, so it
    merges with a full set of the same folder (``vinci pretrain --data A --data B``) to
    give those classes more weight, and a class's samples are those a full run with the
    same seed draws for it. ``keep_unfinished`` keeps the samples cut off at the teacher's
    ``max_seq_len`` instead of drawing again (module docstring). ``on_class(done, total,
    name)`` is called after each class (progress).
    """
    if per_class < 1 or valid_per_class < 1 or test_per_class < 0:
        raise InputError("--per-class and --valid-per-class must be positive")
    files = teacher_files(directory)
    classes = tuple(class_name(f) for f in files)
    chosen = chosen_classes(classes, only)
    parts: dict[str, tuple[list[np.ndarray], list[int]]] = {k: ([], []) for k in
                                                           ("train", "valid", "test")}
    counts = {"train": per_class, "valid": valid_per_class, "test": test_per_class}
    for done, index in enumerate(chosen, start=1):
        path = files[index]
        model = read_gen_json(path).to(device)
        for k, (name, count) in enumerate(counts.items()):
            if count == 0:
                continue
            base = derive_seed(seed, 11, index, k)
            got = _draw(model, count, temperature, lambda r, base=base: derive_seed(base, r),
                        min(batch, max(count, 50)), keep_unfinished=keep_unfinished)
            parts[name][0].extend(got if raw else [quickdraw_style(s) for s in got])
            parts[name][1].extend([index] * len(got))
        if on_class is not None:
            on_class(done, len(chosen), classes[index])
    return LabelledSet(
        classes,
        *(LabelledSplit(sk, np.asarray(lab, dtype=np.int64)) for sk, lab in parts.values()),
    )


def drawer_samples(
    model: SketchRNN,
    per_class: int,
    *,
    guidance: Sequence[float],
    valid_per_class: int = 100,
    temperature: float = 1.0,
    seed: int = 0,
    batch: int = 500,
    raw: bool = False,
    only: Sequence[str] | None = None,
    keep_unfinished: bool = False,
    on_class: Callable[[int, int, str], None] | None = None,
) -> LabelledSet:
    """A class-conditional drawer's own samples as a labelled set, as
    :func:`teacher_samples` makes of teachers: ``per_class`` train and ``valid_per_class``
    validation sketches of every class of ``model``, from a blank page (z from its latent
    bank where it has one), class ``k`` at class guidance ``guidance[k]`` against its
    mean-class model (0: plain; ``classes.class_guidance`` gives a model's own weights).
    Round ``r`` of split ``j`` of class ``k`` is seeded by ``(seed, 11, k, j, r)``;
    ``only`` and ``keep_unfinished`` as in :func:`teacher_samples`."""
    if per_class < 1 or valid_per_class < 1:
        raise InputError("--per-class and --valid-per-class must be positive")
    classes = model.config.classes
    if not classes:
        raise InputError("--drawer: the model has no classes (a labelled set needs a "
                         "class-conditional model, such as default)")
    if len(guidance) != len(classes):
        raise InputError(f"--guidance: {len(guidance)} weights for {len(classes)} classes")
    chosen = chosen_classes(classes, only)
    guide = bind_mean_class(model) if any(guidance[k] for k in chosen) else None
    parts: dict[str, tuple[list[np.ndarray], list[int]]] = {"train": ([], []),
                                                           "valid": ([], [])}
    for done, k in enumerate(chosen, start=1):
        name = classes[k]
        one = bind_class(model, k)
        for j, (split, count) in enumerate((("train", per_class), ("valid", valid_per_class))):
            got = _draw(one, count, temperature,
                        lambda r, k=k, j=j: derive_seed(seed, 11, k, j, r), batch,
                        guide=guide, guidance=float(guidance[k]),
                        keep_unfinished=keep_unfinished)
            parts[split][0].extend(got if raw else [quickdraw_style(s) for s in got])
            parts[split][1].extend([k] * len(got))
        if on_class is not None:
            on_class(done, len(chosen), name)
    return LabelledSet(
        tuple(classes),
        *(LabelledSplit(sk, np.asarray(lab, dtype=np.int64)) for sk, lab in parts.values()),
        LabelledSplit([], np.zeros(0, dtype=np.int64)),
    )
