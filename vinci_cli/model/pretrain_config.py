"""Pre-training hyperparameters and schedules (Ha & Eck 2017, §3.3; magenta's HParams).

:class:`PretrainConfig` holds every setting of a ``vinci pretrain`` run; the learning rate
and the KL weight follow magenta's per-step schedules (:func:`learning_rate`,
:func:`kl_weight`). No torch here: the CLI reads the defaults for its help text.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

from vinci_cli.errors import InputError
from vinci_cli.precision import check_precision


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
    grad_value_clip: float = 1.0
    """Clip every gradient element to ±grad_value_clip (magenta's clip_by_value; a value
    clip, not DDPG's norm clip)."""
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
    precision: str = "fp32"
    """Arithmetic of the training steps (:mod:`vinci_cli.precision`): ``fp32``, or ``bf16``
    — the matmuls and the fused LSTM in bfloat16 under autocast, the loss terms, the weights
    and Adam in fp32. Not in the paper; fp32 by default so that every earlier run repeats.
    On CPUs with AVX512-BF16 (this machine) a drawer's step is 1.8× as fast
    (docs/benchmarks.md); validation and the saved model are fp32 either way."""
    freeze_encoder: bool = False
    """Train the decoder only (with ``--init``): the encoder's weights, and so every latent
    code it gives (the environment's observation, a latent bank), stay as they were. Not in
    the paper, which trains the VAE whole; for a decoder fine-tune that must not move the
    latent space agents were trained on."""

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
        for name in ("learning_rate", "grad_value_clip", "offset_limit"):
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
        check_precision(self.precision)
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
        """Build from a saved mapping; unknown keys (e.g. the old ``grad_clip``) raise."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InputError(f"unknown pre-training setting(s): {', '.join(unknown)}")
        return cls(**data)


def learning_rate(cfg: PretrainConfig, step: int) -> float:
    """lr_t = (lr − lr_min)·decay^t + lr_min (magenta)."""
    return (
        cfg.learning_rate - cfg.min_learning_rate
    ) * cfg.decay_rate**step + cfg.min_learning_rate


def kl_weight(cfg: PretrainConfig, step: int) -> float:
    """w_t = w − (w − w_start)·R^t: Ha & Eck §3.3's annealing, in magenta's parametrisation."""
    return cfg.kl_weight - (cfg.kl_weight - cfg.kl_weight_start) * cfg.kl_decay_rate**step
