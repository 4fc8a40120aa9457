"""The pure scoring measures of the Torrance-style battery (every rule in docs/torrance.md).

Validity (added ink, touching the seed), originality points, flexibility, semantic
diversity, elaboration, resistance to premature closure, and the composite: the mean of
z-scores against a reference population's norms. Numbers in, numbers out, inputs never
mutated; the class bank's verdicts they are given come from :mod:`vinci_cli.creativity.bank`.
Free of torch, like :mod:`vinci_cli.creativity.items`.
"""

from __future__ import annotations

import itertools
import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vinci_cli.errors import InputError
from vinci_cli.sketch.strokes import as_stroke3, ink_length, to_absolute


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
    line_tolerance: float = 0.05
    """Gaming check: added ink is a *single near-straight line* when every added point lies
    within this fraction of the ink's extent of one straight line. 5 % of the line's length
    is a line drawn freehand (a hand wobbles that much), while any figure that bends (an L,
    an arc, a closed contour) strays far more. A DDPG agent learned to fool the judge with
    one long line out of every seed figure; this measures how often a subject does it."""

    def __post_init__(self) -> None:
        if not 0 < self.rare <= self.frequent <= 1:
            raise InputError(
                f"originality thresholds need 0 < rare ({self.rare}) <= frequent "
                f"({self.frequent}) <= 1"
            )
        for name in ("min_new_ink", "touch", "close_tol", "absorb", "line_tolerance"):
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


def added_pen_strokes(strokes: ArrayLike, n_seed: int) -> int:
    """Pen-down strokes drawn by the rows after the seed: the runs of :func:`new_runs`.

    The convention of :func:`~vinci_cli.sketch.strokes.ink_length` and the renderer: the
    line into point ``i`` is drawn when row ``i - 1`` left the pen down, so the first new
    row continues the seed's last stroke when the seed ends pen-down (that continuation is
    one added stroke). Pen-up moves draw nothing; a zero-length pen-down line counts, as
    the renderer draws it as a dot.
    """
    return len(new_runs(strokes, n_seed))


def _extent(points: NDArray) -> float:
    """Largest distance between two of ``points`` (one row at a time: O(n) memory)."""
    pts = np.unique(points, axis=0)
    return max((float(np.hypot(*(pts[i + 1:] - p).T).max()) for i, p in
                enumerate(pts[:-1])), default=0.0)


def single_straight_line(
    strokes: ArrayLike, n_seed: int, tolerance: float = ScoringConfig.line_tolerance
) -> bool:
    """Is the added ink a single near-straight line? (docs/torrance.md, "Gaming checks")

    Every point of the pen-down lines after the seed, over all new strokes (a dashed line
    is still one line), lies within ``tolerance`` × the ink's extent (the largest distance
    between its points) of the principal axis of the ink (its total-least-squares line,
    fitted to the lines resampled every extent/100, so each part weighs by its length).
    Needs an extent > 0: no added ink is False (it is already invalid: too little ink).
    """
    runs = new_runs(strokes, n_seed)
    if not runs:
        return False
    pts = np.concatenate(runs)
    extent = _extent(pts)
    if extent <= 0:
        return False
    dense = np.concatenate([densify(r, extent / 100) for r in runs])
    centre = dense.mean(axis=0)
    # The last right-singular vector is the line's normal (the direction of least spread).
    normal = np.linalg.svd(dense - centre, full_matrices=False)[2][-1]
    # A band around a line is convex, so the vertices bound every segment between them.
    return bool(np.abs((pts - centre) @ normal).max() <= tolerance * extent)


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


def composite_reference(subjects: int, responses_per_item: int) -> str:
    """One sentence saying what a run's composites are relative to (tables, report, CLI).

    The norms are the run's own responses to each item, every subject's together; no fixed
    reference population exists, so one subject is compared with itself and scores 0.
    """
    if subjects <= 1:
        return (
            "Composite: mean z-score against this run's own responses (its only subject, "
            f"{responses_per_item} per item), so the subject's composite is 0 by construction; "
            "a response's composite still shows how it compares with the subject's others. "
            "Run several subjects together to compare them."
        )
    return (
        f"Composite: mean z-score against this run's {subjects} subjects together "
        f"({subjects * responses_per_item} responses per item); it ranks these subjects "
        "against each other and is not comparable across runs."
    )
