"""The items of the TTCT-Figural-style battery, its two forms and their seed figures.

The battery follows the three activities of the Torrance Tests of Creative Thinking,
Figural (Torrance 1966/2008):

1. *picture construction* — one egg / jellybean shape to build a picture on;
2. *picture completion* — incomplete figures (open line fragments) to complete;
3. *repeated figures* — a page of circles (Form B) or pairs of parallel lines (Form A),
   each to be turned into a different object.

Each item's seed is a built-in shape (:mod:`vinci_cli.sketch.shapes`), the same every time.
This module stays free of torch, so the CLI can name the items in its help cheaply.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vinci_cli.errors import InputError
from vinci_cli.sketch.shapes import BLANK, seed_shape
from vinci_cli.sketch.strokes import stroke3_to_polylines

ACTIVITIES = ("construction", "completion", "repeated")
FORMS = ("A", "B")
SEED_SIZE = 160.0
"""Seed figures are drawn this many pixels across (Quick, Draw! sketches span ~255 px; a
seed of ~60% of that leaves room to build around it, as the TTCT page does)."""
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


def battery_starts(form: str = "B") -> tuple[str, ...]:
    """Seed specs of a blank page and every figure of ``form`` at the size the battery draws
    it (``NAME@SIZE``): where training episodes start (``vinci train --battery``)."""
    return (BLANK, *(f"{i.shape}@{SEED_SIZE:g}" for i in battery(form)))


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
