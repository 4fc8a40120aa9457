"""How often the recogniser names a drawer's blank-page drawings their class, over several
sets of samples and temperatures (docs/pretrain.md, "Stage 2").

Usage::

    python benchmarks/drawer_recognised.py [--drawer default runs/drawer-sharp3 ...] \\
        [--teachers ../shared/models/sketch-rnn-js] [--temperatures 0.5] \\
        [--sample-seeds 0 11 12] [--guidance 0 1.5 | own] [--recogniser DIR] [--threads 2] \\
        [--choose-guidance OUT.json [--into MODEL_DIR]]

For every drawer (a model name or folder; one class at a time, ``default:CLASS``, z from
its latent bank), temperature and sample seed: 32 samples a class, judged by the embedded
recogniser (or ``--recogniser DIR``, a trained one not yet embedded); the mean over the
classes and the classes' shares. Seed 0 draws what ``drawer_result.py``'s drawer column
draws, and ``--teachers`` adds each class's teacher with the seeds of its teacher column,
so the three sets show how much one set of 768 drawings moves the figure. ``--guidance W
...`` samples the drawers (not the teachers) with class guidance ``W`` against their
mean-class model (``sampling.sample(guide=)``; 0 = plain sampling, the same drawings as
without the option); ``own`` samples each class at the drawer's own weight (its metadata
``class_guidance``, what ``vinci draw`` uses without ``--guidance``).

``--choose-guidance OUT.json`` picks, per class, the numeric weight of the first drawer
whose drawings were recognised most often, pooled over the sample sets (ties go to the
weight nearest ``DEFAULT_GUIDANCE``), and writes them; with ``--into MODEL_DIR`` they also
go into that model folder's ``config.json`` (metadata ``class_guidance``, and
``class_guidance_chosen_by`` saying how). Choose on sample seeds other than the ones the
figures are reported on (the defaults 0 11 12), e.g. ``--sample-seeds 21 22 23``.

With ``--teachers``, each drawer's per-class counts are pooled over the sample sets and set
against the teacher's: the classes whose pooled share is at least the teacher's, and the
classes where the drawer is below its teacher by more than chance would give (one-sided
Fisher exact test, p < 0.05) — 32 samples a class are few, so a class can fall short of
its teacher by a sample or two when both draw alike (a second set of the teachers' own
samples reaches the first set's share in only 14 of 24 classes, docs/pretrain.md).
"""

from __future__ import annotations

import argparse
import json
import sys
from math import comb
from pathlib import Path

import numpy as np
import torch

from vinci_cli.creativity.recogniser import load_recogniser
from vinci_cli.fileio import write_bytes
from vinci_cli.model.classes import (
    CLASS_GUIDANCE,
    DEFAULT_GUIDANCE,
    bind_class,
    bind_mean_class,
    class_guidance,
)
from vinci_cli.model.sampling import sample
from vinci_cli.model.sketch_rnn_js import read_gen_json
from vinci_cli.model.store import load_model
from vinci_cli.seeding import derive_seed, torch_generator


def fisher_less(a: int, n_a: int, b: int, n_b: int) -> float:
    """One-sided Fisher exact p-value that a share ``a / n_a`` this low or lower would come
    from the same rate as ``b / n_b``: P(X <= a), X hypergeometric (``a + b`` successes
    among ``n_a + n_b`` draws, ``n_a`` of them the first group's)."""
    k, n = a + b, n_a + n_b
    return sum(comb(k, x) * comb(n - k, n_a - x) for x in range(max(0, k - n_b), a + 1)) \
        / comb(n, n_a)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--drawer", nargs="*", default=["default"])
    ap.add_argument("--teachers", type=Path, default=None)
    ap.add_argument("--temperatures", type=float, nargs="+", default=[0.5])
    ap.add_argument("--sample-seeds", type=int, nargs="+", default=[0, 11, 12])
    ap.add_argument("--samples", type=int, default=32)
    ap.add_argument("--guidance", nargs="+", default=["0"],
                    help="weights W, or 'own': each class at the drawer's own weight "
                    "(metadata class_guidance, vinci_cli.model.classes.class_guidance)")
    ap.add_argument("--recogniser", type=Path, default=None)
    ap.add_argument("--choose-guidance", type=Path, default=None, metavar="OUT.json",
                    help="write each class's best numeric --guidance weight of the first "
                    "drawer, pooled over the sample sets (ties: the one nearest "
                    "DEFAULT_GUIDANCE)")
    ap.add_argument("--into", type=Path, default=None, metavar="MODEL_DIR",
                    help="with --choose-guidance: also put the weights into this model "
                    "folder's config.json metadata (class_guidance)")
    ap.add_argument("--classes", nargs="+", default=None, metavar="NAME",
                    help="judge only these classes (default: all 24); not with "
                    "--choose-guidance")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    recogniser = load_recogniser(args.recogniser)
    every = load_model("default").config.classes
    unknown = sorted(set(args.classes or ()) - set(every))
    if unknown or (args.classes and args.choose_guidance is not None):
        ap.error(f"--classes: unknown {unknown}" if unknown
                 else "--classes cannot be used with --choose-guidance")
    # a class keeps its index in the 24, so its samples are those of a full run
    judged = [k for k, c in enumerate(every) if args.classes is None or c in args.classes]
    classes = tuple(every[k] for k in judged)
    # (name, one model per class, the seed stream of drawer_result.py, guide, guidance per
    # class, the one weight of a numeric --guidance of the first drawer else None)
    subjects = []
    for spec in args.drawer:
        drawer = load_model(spec)
        per_class = [bind_class(drawer, k) for k in judged]
        for text in args.guidance:
            own = text == "own"
            w = (class_guidance(drawer, judged, DEFAULT_GUIDANCE) if own
                 else [float(text)] * len(classes))
            name = (f"{spec} own guidance" if own else spec if not any(w)
                    else f"{spec} guidance {w[0]:g}")
            subjects.append((name, per_class, 1, bind_mean_class(drawer) if any(w) else None,
                             w, None if own or spec != args.drawer[0] else w[0]))
    if args.teachers is not None:
        subjects.append(("teachers", [read_gen_json(args.teachers / f"{c}.gen.json")
                                      for c in classes], 2, None, [0.0] * len(classes), None))
    counts: dict[tuple[str, float], np.ndarray] = {}  # recognised, summed over the sets
    for name, models, stream, guide, w, _ in subjects:
        for tau in args.temperatures:
            means, total = [], np.zeros(len(classes), dtype=int)
            for seed in args.sample_seeds:
                hits = []
                for i, (k, cls, model) in enumerate(zip(judged, classes, models, strict=True)):
                    sk = sample(model, args.samples, temperature=tau, guide=guide, guidance=w[i],
                                generator=torch_generator(derive_seed(seed, stream, k)))
                    hits.append(sum(v.label == cls and v.recognized
                                    for v in recogniser.classify(sk)))
                total += hits
                shares = np.asarray(hits) / args.samples
                means.append(float(np.mean(shares)))
                print(f"{name} τ {tau} seed {seed}: {means[-1]:.1%}  "
                      + " ".join(f"{s:.2f}" for s in shares), flush=True)
            counts[name, tau] = total
            print(f"{name} τ {tau}: mean {np.mean(means):.1%} over {len(means)} sets", flush=True)
    n = args.samples * len(args.sample_seeds)
    for (name, tau), got in counts.items():
        if name == "teachers" or ("teachers", tau) not in counts:
            continue
        ref = counts["teachers", tau]
        p = [fisher_less(int(g), n, int(r), n) for g, r in zip(got, ref, strict=True)]
        below = [f"{c} {g}/{r} (p {pc:.3f})"
                 for c, g, r, pc in zip(classes, got, ref, p, strict=True) if pc < 0.05]
        print(f"{name} τ {tau}, pooled over {len(args.sample_seeds)} sets ({n} a class): at "
              f"least the teacher's share in {int((got >= ref).sum())} of {len(classes)} "
              f"classes; below it by more than chance (one-sided Fisher p < 0.05) in "
              f"{len(below)}" + (": " + ", ".join(below) if below else ""), flush=True)
    if args.choose_guidance is not None:
        choose(args, subjects, counts, classes)


def choose(args: argparse.Namespace, subjects: list, counts: dict, classes: tuple) -> None:
    """Each class's numeric weight of the first drawer whose pooled count is highest."""
    tau = args.temperatures[0]
    tried = [(s[5], counts[s[0], tau]) for s in subjects if s[5] is not None]
    weights = {}
    for k, c in enumerate(classes):
        top = max(got[k] for _, got in tried)
        weights[c] = min((w for w, got in tried if got[k] == top),
                         key=lambda w: abs(w - DEFAULT_GUIDANCE))
    write_bytes(args.choose_guidance, (json.dumps(weights, indent=1) + "\n").encode())
    print(f"chosen weights -> {args.choose_guidance}: {weights}")
    if args.into is not None:
        path = args.into / "config.json"
        doc = json.loads(path.read_text())
        doc["metadata"][CLASS_GUIDANCE] = weights
        # always the command that chose these weights (a re-choice replaces the old record)
        doc["metadata"]["class_guidance_chosen_by"] = " ".join(sys.argv)
        write_bytes(path, (json.dumps(doc, indent=2) + "\n").encode())
        print(f"written into {path}")


if __name__ == "__main__":
    main()
