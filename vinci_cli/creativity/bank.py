"""The class-model bank: one Sketch-RNN per class, classification by lowest per-step NLL.

A sketch's score under a model is the per-step NLL of the ``vinci score`` definition
(docs/sketch_rnn.md): stroke-3 pixels → normalised stroke-5 plus an end token; the decoder
reads the start token then rows ``0..n-1`` and is scored on targets ``0..n`` (pen
cross-entropy on all ``n + 1``, the offset mixture density over *pixel* offsets on the ``n``
non-end rows, i.e. normalised NLL ``+ 2 ln s``); ``nll = total / (n + 1)``.

One teacher-forced pass gives, for every step ``t``, the NLL of the actual row ``t``
(``row[t]``) and the pen NLL of an end token at ``t`` (``end[t]``). So the NLL of *every
prefix* comes from the same pass (:func:`prefix_nll`), and so does the NLL of the rows after a
seed given the seed (:func:`conditional_nll`): that is what the Torrance scoring and the
incremental rewards are built on.

Class probabilities are ``p_c ∝ exp(−β · nll_c)`` (a softmax over the bank, β an option);
the *margin* is ``p_best − p_second`` in [0, 1].
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from vinci_cli.errors import InputError, ModelNotFoundError
from vinci_cli.model import store
from vinci_cli.model.scoring import IncrementalScorer, ScoringBank
from vinci_cli.sketch.strokes import as_stroke3, check_finite

GEN_SUFFIX = ".gen.json"
BATCH_SIZE = 32
"""Sketches per stacked teacher-forced pass of :func:`step_nlls_many`."""


@dataclass(frozen=True)
class BankConfig:
    """How the bank turns per-step NLLs into a decision."""

    beta: float = 4.0
    """Inverse temperature of the class softmax ``p_c ∝ exp(−β · nll_c)`` (nll in nats/step)."""
    min_margin: float = 0.2
    """A sketch is *recognised* when ``p_best − p_second`` is at least this."""
    max_nll: float | None = None
    """If set, a sketch is recognised only when its best class NLL (nats/step, pixel density)
    is at most this too: strokes unlike any class are rejected even when one class happens
    to fit them less badly than the others (None: margin only)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.beta) and self.beta > 0):
            raise InputError(f"beta must be a positive number, got {self.beta}")
        if not 0.0 <= self.min_margin <= 1.0:
            raise InputError(f"min_margin must be in [0, 1], got {self.min_margin}")
        if self.max_nll is not None and not math.isfinite(self.max_nll):
            raise InputError(f"max_nll must be a finite number, got {self.max_nll}")


class StepNLL(NamedTuple):
    """Per-step NLLs of one sketch of ``n`` rows under one model (nats, pixel density)."""

    row: NDArray[np.float64]
    """``(n,)``: NLL of target row ``t`` (offset + pen)."""
    end: NDArray[np.float64]
    """``(n + 1,)``: pen NLL of an end token as target ``t``."""


class Classification(NamedTuple):
    """The bank's verdict on one sketch."""

    label: str
    """The class with the lowest NLL."""
    index: int
    """Its index in the bank."""
    probs: NDArray[np.float64]
    """``(K,)`` class probabilities (softmax of ``−β · nll``)."""
    margin: float
    """``p_best − p_second`` (1.0 for a bank of one class)."""
    nll: NDArray[np.float64]
    """``(K,)`` per-step NLL under each class model."""
    recognised: bool
    """``margin >= min_margin`` (and the best NLL ``<= max_nll`` when that is set)."""


# ----------------------------------------------------------------------------- pure maths


def prefix_nll(steps: StepNLL, k: int | None = None) -> float:
    """Per-step NLL of the first ``k`` rows as a sketch of their own (``k = n``: the whole)."""
    n = len(steps.row)
    k = n if k is None else int(k)
    if not 0 <= k <= n:
        raise ValueError(f"prefix length must be in [0, {n}], got {k}")
    return float((steps.row[:k].sum() + steps.end[k]) / (k + 1))


def all_prefix_nll(steps: StepNLL) -> NDArray[np.float64]:
    """``(n + 1,)``: :func:`prefix_nll` for every ``k = 0..n`` at once."""
    cum = np.concatenate([[0.0], np.cumsum(steps.row)])
    return (cum + steps.end) / np.arange(1, len(cum) + 1)


def conditional_nll(steps: StepNLL, n_seed: int) -> float:
    """Per-step NLL of rows ``n_seed..n-1`` and the end token, given the seed rows.

    The surprise of a continuation: the seed is read but not scored.
    """
    n = len(steps.row)
    if not 0 <= n_seed <= n:
        raise ValueError(f"n_seed must be in [0, {n}], got {n_seed}")
    return float((steps.row[n_seed:].sum() + steps.end[n]) / (n - n_seed + 1))


def mixture_conditional_nll(steps: Sequence[StepNLL], n_seed: int) -> float:
    """:func:`conditional_nll` under the uniform mixture of several models (the classes of a
    class-conditional model): ``p(x) = (1/C) Σ_c p(x | c)``, so the continuation given the
    seed weighs each class by how well it explains the seed (Bayes' rule):
    ``[log Σ_c p(seed | c) − log Σ_c p(x | c)] / (n − n_seed + 1)``."""
    if len(steps) == 1:
        return conditional_nll(steps[0], n_seed)
    n = len(steps[0].row)
    if not 0 <= n_seed <= n:
        raise ValueError(f"n_seed must be in [0, {n}], got {n_seed}")
    full = np.array([s.row.sum() + s.end[n] for s in steps])
    seed = np.array([s.row[:n_seed].sum() for s in steps])
    return float((_logsumexp(-seed) - _logsumexp(-full)) / (n - n_seed + 1))


def _logsumexp(a: NDArray[np.float64]) -> float:
    top = float(a.max())
    return top + math.log(float(np.exp(a - top).sum()))


def probabilities(nll: ArrayLike, beta: float) -> NDArray[np.float64]:
    """Softmax of ``−β · nll`` over axis 0 (classes); works for ``(K,)`` or ``(K, n)``."""
    a = -float(beta) * np.asarray(nll, dtype=np.float64)
    a = a - a.max(axis=0, keepdims=True)
    e = np.exp(a)
    return e / e.sum(axis=0, keepdims=True)


def margin(probs: ArrayLike) -> NDArray[np.float64] | float:
    """``p_best − p_second`` over axis 0 (1.0 when there is only one class)."""
    p = np.asarray(probs, dtype=np.float64)
    if p.shape[0] < 2:
        out = np.ones(p.shape[1:])
    else:
        top = np.sort(p, axis=0)
        out = top[-1] - top[-2]
    return float(out) if out.ndim == 0 else out


def target_margin(probs: ArrayLike, target: int) -> float:
    """``p_target − max_{c ≠ target} p_c`` in [−1, 1] (one sketch, ``probs (K,)``)."""
    p = np.asarray(probs, dtype=np.float64)
    if len(p) < 2:
        return 1.0
    return float(p[target] - np.delete(p, target).max())


# ----------------------------------------------------------------------------- the passes


def stacked(models: Sequence[torch.nn.Module]) -> Any:
    """Sketch-RNN's stacked scoring bank (float32; models of one shape run as one bmm)."""
    return ScoringBank(list(models), dtype=torch.float32)


def _scorer(models: Any, batch: int) -> Any:
    """Sketch-RNN's incremental scorer over ``models`` (a list or a stacked bank)."""
    bank = models if isinstance(models, ScoringBank) else stacked(models)
    return IncrementalScorer(bank, batch=batch)


def step_nlls_many(
    models: Any,
    sketches: Sequence[ArrayLike],
    batch_size: int = BATCH_SIZE,
    on_batch: Callable[[], None] | None = None,
) -> list[list[StepNLL]]:
    """``[model][sketch]`` per-step NLLs of stroke-3 pixel ``sketches`` (teacher forced).

    One stacked decoder step per time step for all models and a batch of sketches;
    ``prefix_nll(result[m][i])`` is ``sketch_nll(models, sketches)[m, i]`` (float32 maths).
    ``on_batch()`` is called after each batch (for a progress bar).
    """
    models = models if isinstance(models, ScoringBank) else stacked(models)
    sk = [check_finite(as_stroke3(s)) for s in sketches]
    out: list[list[StepNLL | None]] = [[None] * len(sk) for _ in range(len(models))]
    order = np.argsort([len(s) for s in sk], kind="stable")
    for start in range(0, len(sk), batch_size):
        chunk = [int(i) for i in order[start : start + batch_size]]
        lengths = [len(sk[i]) for i in chunk]
        steps = max(lengths)
        rows = np.zeros((len(chunk), steps, 3), dtype=np.float32)
        for b, i in enumerate(chunk):
            rows[b, : lengths[b]] = sk[i]
        inc = _scorer(models, len(chunk))
        row_nll = np.zeros((len(models), len(chunk), steps))
        end_nll = np.zeros((len(models), len(chunk), steps + 1))
        for t in range(steps):
            end_nll[:, :, t] = inc.end_nll()
            row_nll[:, :, t] = inc.score(rows[:, t])
        end_nll[:, :, steps] = inc.end_nll()
        for b, i in enumerate(chunk):
            n = lengths[b]
            for m in range(len(models)):
                out[m][i] = StepNLL(row_nll[m, b, :n].copy(), end_nll[m, b, : n + 1].copy())
        if on_batch is not None:
            on_batch()
    return out  # type: ignore[return-value]


def step_nlls(model: torch.nn.Module, sketches: Sequence[ArrayLike]) -> list[StepNLL]:
    """Per-step NLLs of ``sketches`` under one model (see :func:`step_nlls_many`)."""
    return step_nlls_many([model], sketches)[0]


# ----------------------------------------------------------------------------- loading


def load_one(spec: str | Path) -> tuple[str, torch.nn.Module]:
    """Load one model (store name, ``default``, directory or ``.gen.json``) and its name."""
    model = store.load_model(str(spec))
    model.eval()
    text = str(spec)
    name = Path(text).name
    for suffix in (GEN_SUFFIX, ".json"):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
    meta_name = getattr(model, "metadata", {}).get("name")
    if (Path(text).exists() and meta_name) or not name:
        name = str(meta_name or name)
    return name, model


def bank_specs(spec: str | Path) -> list[str]:
    """The model specs a ``--bank`` value names: a directory of models, or a comma list."""
    text = str(spec).strip()
    if not text:
        raise InputError("--bank: empty (give a directory of models or NAME,NAME,…)")
    p = Path(text)
    if p.is_dir() and not (p / "config.json").is_file():
        found = sorted(
            str(c)
            for c in p.iterdir()
            if c.name.endswith(GEN_SUFFIX) or (c.is_dir() and (c / "config.json").is_file())
        )
        if not found:
            raise InputError(f"--bank {text}: the directory holds no .gen.json or model dirs")
        return found
    parts = [s.strip() for s in text.split(",") if s.strip()]
    if not parts:
        raise InputError(f"--bank {text!r}: no model names")
    return parts


def default_bank_spec() -> str:
    """Every model in the store except the embedded default, as a ``--bank`` value."""
    names = [m.name for m in store.list_models() if m.name != store.DEFAULT_NAME]
    if len(names) < 2:
        raise InputError(
            "--bank: no class bank given and the model store holds fewer than 2 models; pass "
            "--bank DIR (a folder of .gen.json files or model dirs) or --bank NAME,NAME,…"
        )
    return ",".join(names)


class ClassBank:
    """A bank of class models: batched NLL, classification and per-prefix verdicts."""

    def __init__(
        self,
        models: Sequence[tuple[str, torch.nn.Module]],
        config: BankConfig | None = None,
    ) -> None:
        if not models:
            raise InputError("a class bank needs at least one model")
        names = [n for n, _ in models]
        if len(set(names)) != len(names):
            raise InputError(f"class bank: duplicate class names in {', '.join(names)}")
        self.names: list[str] = names
        self.models: list[torch.nn.Module] = [m for _, m in models]
        self.config = config or BankConfig()
        self._stacked: Any = None

    @property
    def scoring(self) -> Any:
        """The bank's models stacked for batched scoring (built once, on first use)."""
        if self._stacked is None:
            self._stacked = stacked(self.models)
        return self._stacked

    @classmethod
    def load(cls, spec: str | Path, config: BankConfig | None = None) -> ClassBank:
        """Load a bank from a ``--bank`` value (directory or comma list of model specs)."""
        models = []
        for s in bank_specs(spec):
            try:
                models.append(load_one(s))
            except ModelNotFoundError as exc:
                raise ModelNotFoundError(f"--bank: {exc}") from None
        return cls(models, config)

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """The bank index of class ``name`` (InputError naming the classes otherwise)."""
        try:
            return self.names.index(name)
        except ValueError:
            raise InputError(
                f"class {name!r} is not in the bank; classes: {', '.join(self.names)}"
            ) from None

    def steps(
        self, sketches: Sequence[ArrayLike], on_batch: Callable[[], None] | None = None
    ) -> list[list[StepNLL]]:
        """``[model][sketch]`` per-step NLLs (one stacked pass for the whole bank)."""
        return step_nlls_many(self.scoring, sketches, on_batch=on_batch)

    def nll(self, sketches: Sequence[ArrayLike]) -> NDArray[np.float64]:
        """``(K, n_sketches)`` per-step NLL of each sketch under each class model."""
        steps = self.steps(sketches)
        return np.array([[prefix_nll(s) for s in per_model] for per_model in steps])

    def verdict(self, nll: ArrayLike) -> Classification:
        """Classify one sketch from its ``(K,)`` NLL vector."""
        v = np.asarray(nll, dtype=np.float64)
        p = probabilities(v, self.config.beta)
        best = int(np.argmin(v))
        m = float(margin(p))
        cap = self.config.max_nll
        ok = m >= self.config.min_margin and (cap is None or float(v[best]) <= cap)
        return Classification(self.names[best], best, p, m, v, ok)

    def classify(self, sketches: Sequence[ArrayLike]) -> list[Classification]:
        """Classify each sketch (lowest NLL wins)."""
        if not len(sketches):
            return []
        nll = self.nll(sketches)
        return [self.verdict(nll[:, i]) for i in range(nll.shape[1])]

    def prefix_verdicts(
        self, steps: Sequence[StepNLL], ks: Sequence[int]
    ) -> list[Classification]:
        """Verdicts on prefixes ``ks`` of one sketch, from its per-model :class:`StepNLL`."""
        table = np.stack([all_prefix_nll(s) for s in steps])  # (K, n+1)
        return [self.verdict(table[:, k]) for k in ks]


class PrefixScorer:
    """Per-step NLLs of a growing sketch under some models, one decoder step per new row.

    Keyed on the prefix: when the next call's sketch starts with the rows already read, only
    the new rows are fed to Sketch-RNN's :class:`IncrementalScorer` (which it wraps, and
    which only ever appends rows); any other sketch restarts from the start token.
    ``reset()`` drops the cache (call it at each episode start). Gives the numbers of
    :func:`step_nlls` for the same rows.
    """

    def __init__(self, models: Any) -> None:
        self._inc = _scorer(models, 1)
        self.n_models = len(self._inc.bank)
        self.reset()

    def reset(self) -> None:
        self._inc.reset()
        self._rows = np.zeros((0, 3), dtype=np.float32)
        self._row_nll: list[np.ndarray] = []
        self._end_nll: list[np.ndarray] = [self._inc.end_nll()[:, 0]]

    def steps(self, strokes: ArrayLike) -> list[StepNLL]:
        """Per-model :class:`StepNLL` of stroke-3 pixel ``strokes`` (reusing the prefix)."""
        s3 = check_finite(as_stroke3(strokes))
        k = len(self._rows)
        if len(s3) < k or not np.array_equal(s3[:k], self._rows):
            self.reset()
            k = 0
        for row in s3[k:]:
            self._row_nll.append(self._inc.score(row[None])[:, 0])
            self._end_nll.append(self._inc.end_nll()[:, 0])
        self._rows = s3.copy()
        rows = np.array(self._row_nll).reshape(-1, self.n_models)
        ends = np.array(self._end_nll)
        return [StepNLL(rows[:, m], ends[:, m]) for m in range(self.n_models)]

    def nll(self, strokes: ArrayLike) -> NDArray[np.float64]:
        """``(n_models,)`` per-step NLL of the whole sketch so far."""
        return np.array([prefix_nll(s) for s in self.steps(strokes)])
