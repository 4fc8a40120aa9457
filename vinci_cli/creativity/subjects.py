"""The test takers: Sketch-RNN models and trained agents, and the :class:`Responder` that
draws their responses to the battery's items (used by ``vinci draw`` too).

A model subject is written ``NAME`` or ``NAME@TEMP`` (a sampling temperature for that
subject only), and ``bestK:NAME[@TEMP]`` for the model that *generates and tests*: it
draws K candidates for each response and keeps those the ``creative`` reward scores best,
preferring a class it has not drawn yet for the item (:func:`pick_responses`). An agent
subject is a trained agent's run directory.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vinci_cli.creativity.items import Item
from vinci_cli.errors import InputError, VinciError
from vinci_cli.model import store
from vinci_cli.model.classes import DEFAULT_GUIDANCE, choose_labels, class_guidance
from vinci_cli.model.sampling import sample
from vinci_cli.rewards.registry import load_reward
from vinci_cli.rl import trainer
from vinci_cli.seeding import make_rng, torch_generator
from vinci_cli.sketch.strokes import as_stroke3

DEFAULT_TEMPERATURE = 0.5
"""Sampling temperature of a model subject given without ``@T``."""
SEARCH_REWARD = "creative"
"""The reward a ``bestK:`` subject tests its candidates with (recognisable and novel, judged
by the embedded recogniser; docs/creativity.md)."""
NEW_CLASS_BONUS = 0.5
"""What a candidate recognised as a class not yet among the item's chosen responses adds to
its reward when a ``bestK:`` subject picks (a quarter of the reward's range: a recognised
new idea beats a slightly better-scored repeat, never an unrecognised one)."""
_BEST = re.compile(r"best([0-9]+):(.+)")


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
    candidates: int = 1
    """Candidates drawn per response by a generate-and-test model subject (``bestK:``)."""
    guidance: float | None = 0.0
    """Class guidance weight (models only; 0 = plain sampling, ``sampling.sample``; ``None``
    = the model's own weight per class, ``classes.class_guidance``, else
    :data:`DEFAULT_GUIDANCE`, for a class-conditional model; 0 for one without classes)."""


def parse_model_subject(text: str, temperature: float = DEFAULT_TEMPERATURE) -> Subject:
    """``NAME``, ``NAME@T`` (a temperature for this subject only) or ``bestK:NAME[@T]`` (K
    candidates per response, the best kept) → :class:`Subject`."""
    best = _BEST.fullmatch(text)
    if best:
        k = int(best.group(1))
        if k < 1:
            raise InputError(f"--model {text}: best-of needs at least 1 candidate, got {k}")
        inner = parse_model_subject(best.group(2), temperature)
        return inner._replace(name=f"best{k}:{inner.name}", candidates=k)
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
    """A trained agent's run directory → :class:`Subject` (named ``agent:DIRNAME``)."""
    return Subject(f"agent:{Path(run_dir).name or run_dir}", "agent", str(run_dir), None)


def subject_label(spec: str) -> str:
    """A short display name of a model spec: the store name or the file's stem."""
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


def pick_responses(scores: Sequence[float], labels: Sequence[str | None], n: int,
                   new_class_bonus: float) -> list[int]:
    """Which ``n`` of the candidates a generate-and-test subject keeps, in order: each pick
    is the highest ``score + new_class_bonus·[its label is recognised and not yet picked]``
    among those left (ties: the earlier candidate). So the responses are the best-scored
    ideas, a new idea preferred — the flexibility the test counts (Torrance's "think of
    as many different ideas as you can")."""
    if n > len(scores):
        raise ValueError(f"{n} responses from {len(scores)} candidates")
    left, chosen, used = list(range(len(scores))), [], set()
    for _ in range(n):
        best = max(left, key=lambda j: (scores[j] + new_class_bonus * (
            labels[j] is not None and labels[j] not in used), -j))
        left.remove(best)
        chosen.append(best)
        if labels[best] is not None:
            used.add(labels[best])
    return chosen


class Responder:
    """Draws responses to items for one subject (loads its model or agent once).

    ``trust`` (``--trust-run``) lets an agent's run folder name its reward by
    ``module:attr`` or ``file.py:attr`` (:func:`vinci_cli.rl.trainer.load_agent`)."""

    def __init__(self, subject: Subject, max_len: int | None = None,
                 trust: bool = False) -> None:
        self.subject = subject
        self.max_len = max_len
        self.last_classes: list[str] = []
        """The classes of the last :meth:`draw` of a class-conditional model (else empty)."""
        self.search = load_reward(SEARCH_REWARD) if subject.candidates > 1 else None
        self.guide = None
        self.own_guidance = False
        """Guide each class by the model's own weight (``classes.class_guidance``)."""
        self.last_guidance: list[float] = []
        """The guidance weight of each sketch of the last :meth:`draw` (a model's)."""
        if subject.kind == "model":
            self.model = store.load_model(subject.spec)
            if subject.guidance is None:
                try:
                    self.guide = store.load_guide(subject.spec, self.model)
                    w = DEFAULT_GUIDANCE
                    self.own_guidance = True
                except InputError:  # no classes: nothing to guide against
                    w = 0.0
                self.subject = subject = subject._replace(guidance=w)
            elif subject.guidance:
                self.guide = store.load_guide(subject.spec, self.model)
            self.agent = None
        elif subject.kind == "agent":
            self.agent = trainer.load_agent(subject.spec, trust=trust)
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
        seed_strokes = as_stroke3(seed_strokes)

        if self.model is not None:
            assert self.subject.temperature is not None
            gen = torch_generator(seed)
            labels = None
            classes = self.model.config.classes
            m = n * self.subject.candidates
            if classes:
                labels = choose_labels(self.model, seed_strokes, m, make_rng(seed))
                self.last_classes = [classes[k] for k in labels]
            else:
                self.last_classes = [str(self.model.metadata["class"])] * m if (
                    "class" in self.model.metadata) else []
            if self.own_guidance:
                rows = [0] * m if labels is None else labels
                self.last_guidance = class_guidance(self.model, rows, DEFAULT_GUIDANCE)
            else:
                self.last_guidance = [float(self.subject.guidance or 0.0)] * m
            drawn = [
                as_stroke3(s)
                for s in sample(
                    self.model,
                    m,
                    seed_strokes=seed_strokes,
                    temperature=self.subject.temperature,
                    max_len=self.max_len,
                    labels=labels,
                    generator=gen,
                    guide=self.guide,
                    guidance=self.last_guidance,
                )
            ]
            if self.search is None:
                return drawn
            scores, found = self.search.score_each(drawn, [len(seed_strokes)] * m)
            keep = pick_responses(scores, found, n, NEW_CLASS_BONUS)
            self.last_classes = [self.last_classes[i] for i in keep] if self.last_classes else []
            self.last_guidance = [self.last_guidance[i] for i in keep]
            return [drawn[i] for i in keep]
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
