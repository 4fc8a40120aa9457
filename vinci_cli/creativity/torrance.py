"""A TTCT-Figural-style battery and its machine scoring (every rule in docs/torrance.md).

The battery follows the three activities of the Torrance Tests of Creative Thinking,
Figural (Torrance 1966/2008):

1. *picture construction* — one egg / jellybean shape to build a picture on;
2. *picture completion* — incomplete figures (open line fragments) to complete;
3. *repeated figures* — a page of circles (Form B) or pairs of parallel lines (Form A),
   each to be turned into a different object.

Each item's seed is a built-in shape (:mod:`vinci_cli.sketch.shapes`), the same every time. A
subject (a Sketch-RNN model or a trained agent) gives ``N`` responses per item: stroke-3
drawings whose first ``n_seed`` rows are the seed.

The scoring functions below are pure (numbers in, numbers out, inputs never mutated); the
class bank's verdicts come from :mod:`vinci_cli.creativity.bank`.
"""

from __future__ import annotations

import itertools
import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vinci_cli.errors import InputError
from vinci_cli.seeding import derive_seed
from vinci_cli.sketch.shapes import seed_shape
from vinci_cli.sketch.strokes import as_stroke3, ink_length, stroke3_to_polylines, to_absolute

if TYPE_CHECKING:
    import torch

    from vinci_cli.creativity.bank import ClassBank

ACTIVITIES = ("construction", "completion", "repeated")
FORMS = ("A", "B")
SEED_SIZE = 160.0
"""Seed figures are drawn this many pixels across (Quick, Draw! sketches span ~255 px; a
seed of ~60% of that leaves room to build around it, as the TTCT page does)."""
DEFAULT_TEMPERATURE = 0.5
"""Sampling temperature of a model subject given without ``@T``."""

COMPLETION_SHAPES = (
    "fragment-hook",
    "fragment-wave",
    "fragment-corner",
    "fragment-loop",
    "fragment-dots",
    "fragment-open-circle",
    "fragment-steps",
    "fragment-brackets",
    "fragment-angle",
)


# ----------------------------------------------------------------------------- the items

_SHAPE_WORDS = {
    "fragment-hook": "a 'J' hook",
    "fragment-wave": "a wave",
    "fragment-corner": "a corner with a gap",
    "fragment-loop": "a ribbon loop, open at both ends",
    "fragment-dots": "a dotted arc",
    "fragment-open-circle": "a circle with a gap",
    "fragment-steps": "a staircase",
    "fragment-brackets": "two facing arcs",
    "fragment-angle": "a chevron with a short arm",
}


class Item(NamedTuple):
    """One item of the battery."""

    name: str
    """Unique item name (``construction``, ``completion-hook``, ``repeated-circles`` …)."""
    activity: str
    """``construction``, ``completion`` or ``repeated``."""
    shape: str
    """The seed shape's name in :mod:`vinci_cli.sketch.shapes`."""
    description: str
    seed: NDArray[np.float32]
    """The seed as stroke-3 pixels."""
    gap: tuple[tuple[float, float], tuple[float, float]] | None
    """Completion items: the two open ends whose joining closes the figure."""


def figure_gap(seed: ArrayLike) -> tuple[tuple[float, float], tuple[float, float]]:
    """The gap of an incomplete figure: the two open ends a closure would join.

    One pen-down run: its first and last points. Several runs: the closest pair of run
    ends that belong to *different* runs (the corner's missing vertex, the bracket's top).
    """
    lines = stroke3_to_polylines(seed)
    if not lines:
        raise InputError("an incomplete figure needs at least one line")
    if len(lines) == 1:
        a, b = lines[0][0], lines[0][-1]
    else:
        ends = [(i, p) for i, line in enumerate(lines) for p in (line[0], line[-1])]
        best = None
        for x in range(len(ends)):
            for y in range(x + 1, len(ends)):
                if ends[x][0] == ends[y][0]:
                    continue
                d = float(np.hypot(*(ends[x][1] - ends[y][1])))
                if best is None or d < best[0]:
                    best = (d, ends[x][1], ends[y][1])
        assert best is not None
        a, b = best[1], best[2]
    return (float(a[0]), float(a[1])), (float(b[0]), float(b[1]))


def battery(form: str = "B") -> list[Item]:
    """The battery's items for ``form`` (A: parallel lines, B: circles), in order."""
    form = form.upper()
    if form not in FORMS:
        raise InputError(f"--form {form!r}: use A (parallel lines) or B (circles)")
    items = [
        Item(
            "construction",
            "construction",
            "egg",
            "Build a picture on an egg / jellybean shape.",
            seed_shape("egg", SEED_SIZE),
            None,
        )
    ]
    for shape in COMPLETION_SHAPES:
        seed = seed_shape(shape, SEED_SIZE)
        items.append(
            Item(
                f"completion-{shape.removeprefix('fragment-')}",
                "completion",
                shape,
                f"Complete the incomplete figure: {_SHAPE_WORDS.get(shape, shape)}.",
                seed,
                figure_gap(seed),
            )
        )
    rep = "circle" if form == "B" else "parallel-lines"
    what = "circles" if form == "B" else "parallel-lines"
    items.append(
        Item(
            f"repeated-{what}",
            "repeated",
            rep,
            f"Turn each {'circle' if form == 'B' else 'pair of parallel lines'} into a "
            "different object.",
            seed_shape(rep, SEED_SIZE),
            None,
        )
    )
    return items


def find_item(name: str, form: str = "B") -> Item:
    """The item called ``name`` (InputError listing the names otherwise)."""
    items = battery(form)
    for item in items:
        if item.name == name:
            return item
    other = battery("A" if form.upper() == "B" else "B")
    for item in other:
        if item.name == name:
            return item
    names = sorted({i.name for i in items + other})
    raise InputError(f"unknown Torrance item {name!r}; items: {', '.join(names)}")


# ----------------------------------------------------------------------------- scoring rules


@dataclass(frozen=True)
class ScoringConfig:
    """Every threshold of the machine scoring (docs/torrance.md explains each rule)."""

    min_new_ink: float = 0.25
    """Validity: the response adds at least this much ink, as a fraction of the seed's
    bounding-box diagonal."""
    touch: float = 0.15
    """Validity: some new ink lies inside the seed's bounding box grown by this fraction of
    its diagonal on every side (the response touches or extends the seed's region)."""
    frequent: float = 0.05
    """Originality: a class given by at least this share of the reference population's
    valid responses to the item scores 0 points."""
    rare: float = 0.02
    """Originality: a share below this scores 2 points (in between: 1)."""
    straightness: float = 1.1
    """Closure: a closing path no longer than this times the gap's width is near-straight."""
    close_tol: float = 0.1
    """Closure: a stroke reaches a gap end when it passes within this fraction of the seed's
    diagonal of it (capped at 40% of the gap width, so narrow gaps stay meaningful)."""
    early_strokes: int = 1
    """Closure: a closure by one of the first this-many new strokes is *early*."""
    absorb: float = 3.0
    """Closure: a closing stroke that draws more than this many gap widths of ink besides the
    closure absorbs the figure into a larger form (2 points)."""
    originality_pool: str = "item"
    """Originality: the class shares are counted over the valid responses to the same item
    (``item``, the TTCT's way) or over every valid response of the run (``run``: small runs,
    where one response per item is already 5 %)."""

    def __post_init__(self) -> None:
        if not 0 < self.rare <= self.frequent <= 1:
            raise InputError(
                f"originality thresholds need 0 < rare ({self.rare}) <= frequent "
                f"({self.frequent}) <= 1"
            )
        for name in ("min_new_ink", "touch", "close_tol", "absorb"):
            if not getattr(self, name) >= 0:
                raise InputError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not self.straightness >= 1.0:
            raise InputError(f"straightness must be >= 1, got {self.straightness}")
        if self.early_strokes < 1:
            raise InputError(f"early_strokes must be >= 1, got {self.early_strokes}")
        if self.originality_pool not in ("item", "run"):
            raise InputError(
                f"--originality-pool {self.originality_pool!r}: use item or run"
            )


def _diag(points: NDArray) -> float:
    if not len(points):
        return 0.0
    span = points.max(axis=0) - points.min(axis=0)
    return float(np.hypot(span[0], span[1]))


def new_runs(strokes: ArrayLike, n_seed: int) -> list[NDArray[np.float64]]:
    """Absolute pen-down runs drawn by rows ``>= n_seed`` (a run's point before the first
    new line is included, so a stroke that starts on the seed's end starts there)."""
    s3 = as_stroke3(strokes)
    pts = to_absolute(s3).astype(np.float64)
    runs: list[list[int]] = []
    cur: list[int] = []
    for i in range(max(n_seed, 1), len(s3)):
        drawn = s3[i - 1, 2] <= 0.5
        if drawn:
            if not cur:
                cur = [i - 1]
            cur.append(i)
        elif cur:
            runs.append(cur)
            cur = []
    if cur:
        runs.append(cur)
    return [pts[r] for r in runs]


def densify(points: ArrayLike, step: float) -> NDArray[np.float64]:
    """Resample a polyline so that consecutive points are at most ``step`` apart."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(p) < 2 or step <= 0:
        return p.copy()
    out = [p[:1]]
    for a, b in itertools.pairwise(p):
        k = max(1, math.ceil(float(np.hypot(*(b - a))) / step))
        t = np.linspace(0.0, 1.0, k + 1)[1:, None]
        out.append(a + t * (b - a))
    return np.concatenate(out)


def added_ink(strokes: ArrayLike, n_seed: int) -> float:
    """Ink length (pixels) of the lines drawn by rows ``>= n_seed``."""
    s3 = as_stroke3(strokes)
    return ink_length(s3) - ink_length(s3[:n_seed])


class Validity(NamedTuple):
    """The geometric half of the validity gate."""

    new_ink: float
    """Pixels of ink added after the seed."""
    enough_ink: bool
    touches: bool
    """Some new ink lies in the seed's (grown) region."""

    @property
    def ok(self) -> bool:
        return self.enough_ink and self.touches


def builds_on_seed(strokes: ArrayLike, n_seed: int, config: ScoringConfig) -> Validity:
    """Does the response add enough ink, touching or extending the seed's region?"""
    s3 = as_stroke3(strokes)
    seed_pts = to_absolute(s3[:n_seed]).astype(np.float64)
    diag = max(_diag(seed_pts), 1.0)
    ink = added_ink(s3, n_seed)
    lo = seed_pts.min(axis=0) - config.touch * diag if len(seed_pts) else np.zeros(2)
    hi = seed_pts.max(axis=0) + config.touch * diag if len(seed_pts) else np.zeros(2)
    touches = False
    for run in new_runs(s3, n_seed):
        pts = densify(run, diag / 50)
        if np.any(np.all((pts >= lo) & (pts <= hi), axis=1)):
            touches = True
            break
    return Validity(ink, ink >= config.min_new_ink * diag, touches)


def originality_points(share: float, config: ScoringConfig) -> int:
    """TTCT-style infrequency points of a class given by ``share`` of the population."""
    if share >= config.frequent:
        return 0
    if share >= config.rare:
        return 1
    return 2


def class_shares(labels: Sequence[str]) -> dict[str, float]:
    """Share of each class among ``labels`` (the reference population's valid responses)."""
    counts = Counter(labels)
    total = sum(counts.values())
    return {k: v / total for k, v in counts.items()} if total else {}


def flexibility(labels: Sequence[str]) -> int:
    """Number of distinct classes among a subject's valid responses."""
    return len(set(labels))


def semantic_diversity(probs: ArrayLike) -> float:
    """Entropy (nats) of the mean class distribution of ``probs (n, K)``.

    The semantic diversity score of DoodlerGAN (Ge et al. 2021), without their
    creature-probability factor: 0 when every response is the same class, ``ln K`` at most.
    """
    p = np.asarray(probs, dtype=np.float64)
    if p.size == 0:
        return 0.0
    mean = p.reshape(-1, p.shape[-1]).mean(axis=0)
    mean = mean[mean > 0]
    return float(-(mean * np.log(mean)).sum())


class Elaboration(NamedTuple):
    """What was added after the response first became recognisable."""

    strokes: int
    """Pen-down runs that start after the first recognisable prefix."""
    ink: float
    """Ink length (pixels) drawn after it."""
    first_row: int | None
    """Rows in the first recognisable prefix (None: never recognised)."""


def elaboration(strokes: ArrayLike, first_row: int | None) -> Elaboration:
    """Strokes and ink drawn after the first ``first_row`` rows (the first recognisable
    prefix); nothing counts when the response was never recognised."""
    s3 = as_stroke3(strokes)
    if first_row is None:
        return Elaboration(0, 0.0, None)
    k = int(first_row)
    ink = ink_length(s3) - ink_length(s3[:k])
    # A run starts at row i (i >= 1) when row i-1 lifted the pen and row i leaves it down.
    starts = 0
    for i in range(max(k, 1), len(s3) - 1):
        if s3[i - 1, 2] > 0.5 and s3[i, 2] <= 0.5:
            starts += 1
    return Elaboration(starts, float(ink), k)


def stroke_ends(strokes: ArrayLike, n_seed: int) -> list[int]:
    """Row counts ``k > n_seed`` at which a new pen-down run ends (its lift row + 1), and
    the full length: the prefixes at which recognisability is checked."""
    s3 = as_stroke3(strokes)
    ks = [i + 1 for i in range(n_seed, len(s3)) if s3[i, 2] > 0.5]
    if len(s3) > n_seed and (not ks or ks[-1] != len(s3)):
        ks.append(len(s3))
    return ks


class Closure(NamedTuple):
    """Resistance to premature closure of one completion response."""

    score: int
    """0 premature (early, near-straight), 1 closed later or irregularly, 2 open or
    absorbed into a larger form."""
    reason: str
    """``open``, ``straight-early``, ``late``, ``irregular``, ``multi-stroke`` or
    ``absorbed``."""
    stroke: int | None
    """Index (among the new strokes) of the stroke that closed the gap."""
    ratio: float | None
    """Closing path length / gap width."""


def _nearest(points: NDArray, target: ArrayLike) -> tuple[int, float]:
    d = np.hypot(points[:, 0] - target[0], points[:, 1] - target[1])
    i = int(np.argmin(d))
    return i, float(d[i])


def _run_gap(
    run: NDArray, diag: float
) -> NDArray[np.float64]:
    return densify(run, max(diag / 100, 0.25))


def premature_closure(
    strokes: ArrayLike,
    n_seed: int,
    gap: tuple[ArrayLike, ArrayLike],
    config: ScoringConfig,
) -> Closure:
    """Score resistance to premature closure (docs/torrance.md, "Closure").

    A new stroke *closes* the gap when it passes within the tolerance of both gap ends. The
    first such stroke decides: if it also draws more than ``absorb`` gap widths of other
    ink, the figure is absorbed into a larger form (2); else if it is among the first
    ``early_strokes`` new strokes and its path between the ends is at most
    ``straightness`` × the gap width, the closure is premature (0); otherwise it is late or
    irregular (1). Without a single closing stroke, new strokes that reach the two ends
    and touch each other close it together (1, multi-stroke); else the figure stays open
    (2).
    """
    s3 = as_stroke3(strokes)
    p, q = np.asarray(gap[0], dtype=np.float64), np.asarray(gap[1], dtype=np.float64)
    width = float(np.hypot(*(p - q)))
    diag = max(_diag(to_absolute(s3[:n_seed]).astype(np.float64)), 1.0)
    tol = min(config.close_tol * diag, 0.4 * width) if width > 0 else config.close_tol * diag
    runs = [_run_gap(r, diag) for r in new_runs(s3, n_seed)]
    near_p, near_q = [], []
    for j, run in enumerate(runs):
        ip, dp = _nearest(run, p)
        iq, dq = _nearest(run, q)
        near_p.append(dp <= tol)
        near_q.append(dq <= tol)
        if dp <= tol and dq <= tol:
            lo, hi = sorted((ip, iq))
            seg = np.hypot(*np.diff(run, axis=0).T)
            path = float(seg[lo:hi].sum())
            total = float(seg.sum())
            ratio = path / width if width > 0 else math.inf
            if total - path > config.absorb * max(width, tol):
                return Closure(2, "absorbed", j, ratio)
            if j < config.early_strokes and ratio <= config.straightness:
                return Closure(0, "straight-early", j, ratio)
            return Closure(1, "late" if j >= config.early_strokes else "irregular", j, ratio)
    # Several strokes together: one reaches p, one reaches q, linked by touching strokes.
    if any(near_p) and any(near_q):
        linked = _linked(runs, tol)
        for a in (j for j, v in enumerate(near_p) if v):
            for b in (j for j, v in enumerate(near_q) if v):
                if linked[a][b]:
                    return Closure(1, "multi-stroke", max(a, b), None)
    return Closure(2, "open", None, None)


def _linked(runs: Sequence[NDArray], tol: float) -> list[list[bool]]:
    """Transitive "touches" relation between runs (within ``tol``)."""
    n = len(runs)
    adj = [[i == j for j in range(n)] for i in range(n)]
    for i in range(n):
        for j in range(i + 1, n):
            d = np.hypot(
                runs[i][:, None, 0] - runs[j][None, :, 0], runs[i][:, None, 1] - runs[j][None, :, 1]
            )
            adj[i][j] = adj[j][i] = bool(d.min() <= tol)
    for k in range(n):  # Floyd–Warshall closure
        for i in range(n):
            if adj[i][k]:
                for j in range(n):
                    adj[i][j] = adj[i][j] or adj[k][j]
    return adj


# ----------------------------------------------------------------------------- the composite

MEASURES = ("fluency", "flexibility", "originality", "surprise", "elaboration", "closure")
"""The per-response measures z-scored into the composite (closure: completion items only)."""


def response_measures(
    valid: bool,
    new_class: bool,
    originality: int,
    surprise: float | None,
    elaboration_strokes: int,
    closure: int | None,
) -> dict[str, float | None]:
    """The per-response values whose subject sums are the TTCT totals.

    Invalid responses earn nothing: 0 everywhere, ``surprise`` None (it is filled with the
    population's lowest valid surprise before z-scoring, see :func:`fill_surprise`).
    ``new_class`` is 1 when the class was not used by the subject's earlier valid
    responses to the item, so its sum is the flexibility count.
    """
    return {
        "fluency": float(valid),
        "flexibility": float(valid and new_class),
        "originality": float(originality) if valid else 0.0,
        "surprise": float(surprise) if valid and surprise is not None else None,
        "elaboration": float(elaboration_strokes) if valid else 0.0,
        "closure": (float(closure) if valid else 0.0) if closure is not None else None,
    }


def fill_surprise(rows: Sequence[Mapping[str, float | None]]) -> list[dict[str, float | None]]:
    """Give invalid responses the population's lowest valid surprise (no credit)."""
    known = [r["surprise"] for r in rows if r.get("surprise") is not None]
    low = min(known) if known else None
    out = []
    for r in rows:
        r2 = dict(r)
        if r2.get("surprise") is None and low is not None:
            r2["surprise"] = low
        out.append(r2)
    return out


class Norms(NamedTuple):
    """Mean and standard deviation of each measure over a reference population."""

    mean: dict[str, float]
    std: dict[str, float]


def norms(rows: Sequence[Mapping[str, float | None]]) -> Norms:
    """Per-measure mean and (population) std over response rows; None values skipped."""
    mean, std = {}, {}
    for m in MEASURES:
        vals = [float(r[m]) for r in rows if r.get(m) is not None]
        if vals:
            mean[m] = float(np.mean(vals))
            std[m] = float(np.std(vals))
    return Norms(mean, std)


def zscore(value: float | None, measure: str, ref: Norms) -> float | None:
    """``(value − mean) / std`` against the norms (0 when the population does not vary)."""
    if value is None or measure not in ref.mean:
        return None
    sd = ref.std[measure]
    return 0.0 if sd <= 1e-12 else (float(value) - ref.mean[measure]) / sd


def composite(rows: Sequence[Mapping[str, float | None]], ref: Norms) -> float | None:
    """The creativity index of a set of responses to one item: the mean, over measures, of
    the z-score of the rows' mean value against the reference norms (TTCT-style)."""
    zs = []
    for m in MEASURES:
        vals = [float(r[m]) for r in rows if r.get(m) is not None]
        if vals:
            z = zscore(float(np.mean(vals)), m, ref)
            if z is not None:
                zs.append(z)
    return float(np.mean(zs)) if zs else None


# ----------------------------------------------------------------------------- subjects


class Subject(NamedTuple):
    """A test taker: a Sketch-RNN model sampled at a temperature, or a trained agent."""

    name: str
    """Unique display name (``sheep@0.5``, ``agent:run1``)."""
    kind: str
    """``model`` or ``agent``."""
    spec: str
    """The model spec (store name, ``default``, directory, ``.gen.json``) or run directory."""
    temperature: float | None
    """Sampling temperature (models only)."""


def parse_model_subject(text: str, temperature: float = DEFAULT_TEMPERATURE) -> Subject:
    """``NAME`` or ``NAME@T`` (a temperature for this subject only) → :class:`Subject`."""
    spec, t = text, temperature
    head, sep, tail = text.rpartition("@")
    if sep and head:
        try:
            t = float(tail)
            spec = head
        except ValueError:
            pass
    if not spec.strip():
        raise InputError("--model: empty model name")
    if not (math.isfinite(t) and t > 0):
        raise InputError(f"--model {text}: temperature must be > 0, got {t}")
    return Subject(f"{subject_label(spec)}@{t:g}", "model", spec, t)


def agent_subject(run_dir: str) -> Subject:
    from pathlib import Path

    return Subject(f"agent:{Path(run_dir).name or run_dir}", "agent", str(run_dir), None)


def subject_label(spec: str) -> str:
    """A short display name of a model spec: the store name or the file's stem."""
    from pathlib import Path

    name = Path(spec).name
    for suffix in (".gen.json", ".json"):
        name = name.removesuffix(suffix)
    return name or spec


def unique_names(subjects: Sequence[Subject]) -> list[Subject]:
    """Append ``#2``, ``#3`` … to repeated subject names."""
    seen: Counter[str] = Counter()
    out = []
    for s in subjects:
        seen[s.name] += 1
        out.append(s if seen[s.name] == 1 else s._replace(name=f"{s.name}#{seen[s.name]}"))
    return out


class Responder:
    """Draws responses to items for one subject (loads its model or agent once)."""

    def __init__(self, subject: Subject, max_len: int | None = None) -> None:
        self.subject = subject
        self.max_len = max_len
        if subject.kind == "model":
            from vinci_cli.model import store

            self.model = store.load_model(subject.spec)
            self.agent = None
        elif subject.kind == "agent":
            from vinci_cli.errors import VinciError
            from vinci_cli.rl import trainer

            self.agent = trainer.load_agent(subject.spec)
            self.model = None
            try:
                env = self.agent.make_env()
            except VinciError as exc:
                raise InputError(
                    f"--agent {subject.spec}: its environment cannot be built ({exc})"
                ) from None
            try:
                size = int(np.prod(env.observation_space.shape))
            finally:
                env.close()
            if size != self.agent.obs_dim:
                raise InputError(
                    f"--agent {subject.spec}: trained on observations of size "
                    f"{self.agent.obs_dim}, but its environment now gives {size} (a different "
                    "encoder model?)"
                )
        else:  # pragma: no cover - Subject is built by the two constructors above
            raise AssertionError(subject.kind)

    def respond(self, item: Item, n: int, seed: int) -> list[NDArray[np.float32]]:
        """``n`` responses to ``item`` (seed rows first), reproducible from ``seed``."""
        return self.draw(item.seed, n, seed)

    def draw(self, seed_strokes: ArrayLike, n: int, seed: int) -> list[NDArray[np.float32]]:
        """``n`` continuations of stroke-3 pixel ``seed_strokes`` (seed rows first)."""
        from vinci_cli.seeding import torch_generator

        seed_strokes = as_stroke3(seed_strokes)

        if self.model is not None:
            from vinci_cli.model.sampling import sample

            assert self.subject.temperature is not None
            gen = torch_generator(seed)
            return [
                as_stroke3(s)
                for s in sample(
                    self.model,
                    n,
                    seed_strokes=seed_strokes,
                    temperature=self.subject.temperature,
                    max_len=self.max_len,
                    generator=gen,
                )
            ]
        assert self.agent is not None
        env = self.agent.make_env()
        try:
            # The target actor is deterministic; its run's exploration noise, seeded per
            # response, makes the N responses differ (response 0 is the greedy one).
            return [
                as_stroke3(
                    self.agent.rollout(
                        env, seed_strokes=seed_strokes, greedy=(i == 0), seed=seed + i
                    )
                )
                for i in range(n)
            ]
        finally:
            env.close()


# ----------------------------------------------------------------------------- the scoring run


class Scored(NamedTuple):
    """Everything the scoring says about one response."""

    subject: str
    item: str
    index: int
    strokes: NDArray[np.float32]
    n_seed: int
    label: str
    margin: float
    probs: NDArray[np.float64]
    recognised: bool
    validity: Validity
    valid: bool
    first_row: int | None
    elaboration: Elaboration
    closure: Closure | None
    surprise: float | None


def score_responses(
    responses: Mapping[tuple[str, str], Sequence[ArrayLike]],
    items: Mapping[str, Item],
    bank: ClassBank,
    reference: torch.nn.Module | None,
    config: ScoringConfig,
) -> list[Scored]:
    """Classify and score every response (no population statistics yet).

    ``responses[(subject, item)]`` are stroke-3 drawings whose first rows are the item's
    seed; ``bank`` a :class:`vinci_cli.creativity.bank.ClassBank`; ``reference`` a model for the
    surprise term (None: no surprise).
    """
    from vinci_cli.creativity.bank import conditional_nll, step_nlls_many

    keys = [(s, i, k) for (s, i), rs in responses.items() for k in range(len(rs))]
    sketches = [as_stroke3(responses[(s, i)][k]) for s, i, k in keys]
    if not sketches:
        return []
    steps = bank.steps(sketches)
    ref_steps = step_nlls_many([reference], sketches)[0] if reference is not None else None
    out = []
    for j, (s, i, k) in enumerate(keys):
        item = items[i]
        s3 = sketches[j]
        n_seed = len(item.seed)
        per_model = [steps[m][j] for m in range(len(bank))]
        final = bank.prefix_verdicts(per_model, [len(s3)])[0]
        geo = builds_on_seed(s3, n_seed, config)
        valid = bool(geo.ok and final.recognised)
        first = None
        if valid:
            ends = stroke_ends(s3, n_seed)
            for k_rows, v in zip(
                ends, bank.prefix_verdicts(per_model, ends), strict=True
            ):
                if v.recognised and v.label == final.label:
                    first = k_rows
                    break
        elab = elaboration(s3, first)
        closure = (
            premature_closure(s3, n_seed, item.gap, config) if item.gap is not None else None
        )
        surprise = (
            conditional_nll(ref_steps[j], n_seed) if ref_steps is not None and valid else None
        )
        out.append(
            Scored(
                s, i, k, s3, n_seed, final.label, final.margin, final.probs, final.recognised,
                geo, valid, first, elab, closure, surprise,
            )
        )
    return out


def population_scores(
    scored: Sequence[Scored],
    subjects: Sequence[str],
    items: Sequence[Item],
    class_names: Sequence[str],
    config: ScoringConfig,
) -> dict:
    """Originality, flexibility, norms and composites: the population half of the scoring.

    Returns ``{"responses": [...], "subjects": {...}, "norms": {...}}`` with plain JSON
    values (the ``scores.json`` layout of docs/torrance.md, without the run's metadata).
    """
    by_item: dict[str, list[Scored]] = {it.name: [] for it in items}
    for r in scored:
        by_item[r.item].append(r)
    resp_rows: list[dict] = []
    norms_out: dict[str, dict] = {}
    per_subject_item: dict[tuple[str, str], list[dict]] = {}
    run_shares = class_shares([r.label for r in scored if r.valid])
    for it in items:
        rs = by_item[it.name]
        shares = (
            run_shares if config.originality_pool == "run"
            else class_shares([r.label for r in rs if r.valid])
        )
        used: dict[str, set[str]] = {}
        rows = []
        for r in sorted(rs, key=lambda r: (r.subject, r.index)):
            seen = used.setdefault(r.subject, set())
            new_class = r.valid and r.label not in seen
            if r.valid:
                seen.add(r.label)
            orig = originality_points(shares.get(r.label, 0.0), config) if r.valid else 0
            m = response_measures(
                r.valid, new_class, orig, r.surprise, r.elaboration.strokes,
                r.closure.score if r.closure is not None else None,
            )
            rows.append((r, m, orig, shares.get(r.label, 0.0) if r.valid else None))
        filled = fill_surprise([m for _, m, _, _ in rows])
        ref = norms(filled)
        norms_out[it.name] = {"mean": ref.mean, "std": ref.std, "n": len(rs)}
        for (r, _m, orig, share), f in zip(rows, filled, strict=True):
            per_subject_item.setdefault((r.subject, it.name), []).append(f)
            z = composite([f], ref)
            resp_rows.append(_response_json(r, orig, share, class_names, z))
    subj_out: dict[str, dict] = {}
    for s in subjects:
        mine = [r for r in scored if r.subject == s]
        valid = [r for r in mine if r.valid]
        item_scores = {}
        comps = []
        for it in items:
            rows_si = per_subject_item.get((s, it.name), [])
            if not rows_si:
                continue
            ref = Norms(norms_out[it.name]["mean"], norms_out[it.name]["std"])
            c = composite(rows_si, ref)
            if c is not None:
                comps.append(c)
            v_si = [r for r in valid if r.item == it.name]
            item_scores[it.name] = {
                "responses": len(rows_si),
                "fluency": len(v_si),
                "flexibility": flexibility([r.label for r in v_si]),
                "sds": semantic_diversity(np.array([r.probs for r in v_si]))
                if v_si else 0.0,
                "originality": float(sum(x["originality"] for x in rows_si)),
                "composite": c,
            }
        surprises = [r.surprise for r in valid if r.surprise is not None]
        closures = [r.closure.score for r in mine if r.closure is not None and r.valid]
        subj_out[s] = {
            "responses": len(mine),
            "fluency": len(valid),
            "validity": len(valid) / len(mine) if mine else 0.0,
            "flexibility": flexibility([r.label for r in valid]),
            "flexibility_per_item": float(
                np.mean([v["flexibility"] for v in item_scores.values()])
            ) if item_scores else 0.0,
            "sds": semantic_diversity(np.array([r.probs for r in valid])) if valid else 0.0,
            "originality": float(sum(v["originality"] for v in item_scores.values())),
            "originality_per_valid": float(
                sum(v["originality"] for v in item_scores.values()) / len(valid)
            ) if valid else 0.0,
            "surprise": float(np.mean(surprises)) if surprises else None,
            "elaboration_strokes": float(np.mean([r.elaboration.strokes for r in valid]))
            if valid else 0.0,
            "elaboration_ink": float(np.mean([r.elaboration.ink for r in valid]))
            if valid else 0.0,
            "closure": float(np.mean(closures)) if closures else None,
            "composite": float(np.mean(comps)) if comps else None,
            "classes": dict(Counter(r.label for r in valid).most_common()),
            "items": item_scores,
        }
    return {"responses": resp_rows, "subjects": subj_out, "norms": norms_out}


def _response_json(
    r: Scored, orig: int, share: float | None, class_names: Sequence[str], z: float | None
) -> dict:
    top = np.argsort(-r.probs)[:3]
    return {
        "id": f"{_slug(r.subject)}--{r.item}--{r.index}",
        "subject": r.subject,
        "item": r.item,
        "index": r.index,
        "n_seed": r.n_seed,
        "strokes": np.round(r.strokes, 3).tolist(),
        "label": r.label,
        "margin": round(float(r.margin), 6),
        "top_classes": [[class_names[int(t)], round(float(r.probs[t]), 6)] for t in top],
        "recognised": bool(r.recognised),
        "new_ink": round(float(r.validity.new_ink), 3),
        "enough_ink": bool(r.validity.enough_ink),
        "touches_seed": bool(r.validity.touches),
        "valid": bool(r.valid),
        "class_share": None if share is None else round(float(share), 6),
        "originality": int(orig),
        "surprise": None if r.surprise is None else round(float(r.surprise), 6),
        "first_recognised_row": r.first_row,
        "elaboration_strokes": int(r.elaboration.strokes),
        "elaboration_ink": round(float(r.elaboration.ink), 3),
        "closure": None if r.closure is None else int(r.closure.score),
        "closure_reason": None if r.closure is None else r.closure.reason,
        "composite": None if z is None else round(float(z), 6),
    }


def _slug(text: str) -> str:
    import re

    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "subject"


def config_dict(config: ScoringConfig) -> dict:
    from dataclasses import asdict

    return asdict(config)


# ----------------------------------------------------------------------------- a whole run


@dataclass(frozen=True)
class RunConfig:
    """How a battery run is given (the CLI maps its options onto these)."""

    responses: int = 4
    """Responses per subject and item."""
    seed: int = 0
    """Seed of every random draw of the run."""
    form: str = "B"
    """A (parallel lines) or B (circles) for the repeated-figures activity."""
    max_len: int | None = None
    """Most new rows per response (None: each model's own ``max_seq_len``)."""
    png: bool = True
    """Also write a PNG of each response (SVGs are always written)."""

    def __post_init__(self) -> None:
        if self.responses < 1:
            raise InputError(f"--responses must be at least 1, got {self.responses}")
        if self.form.upper() not in FORMS:
            raise InputError(f"--form {self.form!r}: use A (parallel lines) or B (circles)")
        if self.max_len is not None and self.max_len < 1:
            raise InputError(f"--max-len must be at least 1, got {self.max_len}")


def select_items(names: Sequence[str] | None, form: str) -> list[Item]:
    """The battery's items, or only those named (in the battery's order)."""
    items = battery(form)
    if not names:
        return items
    wanted = list(dict.fromkeys(names))
    for n in wanted:
        find_item(n, form)  # raises with the list of names
    known = {i.name for i in items}
    missing = [n for n in wanted if n not in known]
    if missing:
        raise InputError(
            f"--item {missing[0]}: not an item of Form {form.upper()} (see --list)"
        )
    return [i for i in items if i.name in wanted]


def run_battery(
    subjects: Sequence[Subject | Responder],
    items: Sequence[Item],
    bank: ClassBank,
    reference: tuple[str, torch.nn.Module] | None,
    out_dir: str,
    run: RunConfig | None = None,
    scoring: ScoringConfig | None = None,
    on_step: object | None = None,
) -> dict:
    """Run the battery, score it and write ``out_dir`` (scores.json, pictures, index.html).

    Every subject is loaded first (an unknown model or run directory raises before any
    work; pass ready :class:`Responder` objects to load them earlier). A subject or item
    that fails while drawing is recorded in ``failures`` and the rest goes on; the report
    covers what finished. ``on_step(description)`` is called after each unit of work (for
    a progress bar). Returns the ``scores.json`` document.
    """
    from pathlib import Path

    from vinci_cli import __version__, fileio
    from vinci_cli.creativity import report as report_mod

    run = run or RunConfig()
    scoring = scoring or ScoringConfig()
    out = Path(out_dir)
    tick = on_step if callable(on_step) else (lambda _d: None)
    responders = []
    for s in subjects:
        responders.append(s if isinstance(s, Responder) else Responder(s, run.max_len))
        tick(f"loaded {responders[-1].subject.name}")
    subjects = unique_names([r.subject for r in responders])
    failures: list[dict] = []
    responses: dict[tuple[str, str], list[NDArray[np.float32]]] = {}
    for si, (s, resp) in enumerate(zip(subjects, responders, strict=True)):
        for ii, item in enumerate(items):
            try:
                drawn = resp.respond(item, run.responses, derive_seed(run.seed, si, ii))
                for d in drawn:
                    check = as_stroke3(d)
                    if len(check) < len(item.seed) or not np.array_equal(
                        check[: len(item.seed)], item.seed
                    ):
                        raise ValueError("the response does not start with the item's seed")
                responses[(s.name, item.name)] = drawn
            except KeyboardInterrupt:
                raise
            except Exception as exc:  # a failed part is reported, the rest goes on
                failures.append(
                    {"subject": s.name, "item": item.name, "error": _one_line(exc)}
                )
            tick(f"{s.name}: {item.name}")
    items_by_name = {i.name: i for i in items}
    scored = score_responses(
        responses, items_by_name, bank, None if reference is None else reference[1], scoring
    )
    tick("scored")
    pop = population_scores(
        scored, [s.name for s in subjects], items, bank.names, scoring
    )
    doc = {
        "format": "vinci-torrance",
        "format_version": 1,
        "vinci_version": __version__,
        "form": run.form.upper(),
        "seed": run.seed,
        "responses_per_item": run.responses,
        "bank": {
            "classes": list(bank.names),
            "beta": bank.config.beta,
            "min_margin": bank.config.min_margin,
            "max_nll": bank.config.max_nll,
        },
        "reference_model": None if reference is None else reference[0],
        "scoring": config_dict(scoring),
        "items": [
            {
                "name": i.name,
                "activity": i.activity,
                "shape": i.shape,
                "description": i.description,
                "seed": np.round(i.seed, 3).tolist(),
                "gap": None if i.gap is None else [list(i.gap[0]), list(i.gap[1])],
            }
            for i in items
        ],
        "subjects": [
            {"name": s.name, "kind": s.kind, "spec": s.spec, "temperature": s.temperature,
             **pop["subjects"][s.name]}
            for s in subjects
        ],
        "norms": pop["norms"],
        "responses": pop["responses"],
        "failures": failures,
    }
    pictures = out / "responses"
    for row in doc["responses"]:
        from vinci_cli.sketch.formats import SketchRecord
        from vinci_cli.sketch.render import write_sketches

        rec = SketchRecord(np.asarray(row["strokes"], dtype=np.float32), row["n_seed"])
        row["svg"] = f"responses/{row['id']}.svg"
        write_sketches(pictures / f"{row['id']}.svg", rec)
        if run.png:
            row["png"] = f"responses/{row['id']}.png"
            write_sketches(pictures / f"{row['id']}.png", rec, size=192)
    fileio.write_json(out / "scores.json", doc)
    fileio.write_text(out / "index.html", report_mod.render_html(doc, out))
    tick("report written")
    return doc


def _one_line(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {' '.join(str(exc).split())}"
