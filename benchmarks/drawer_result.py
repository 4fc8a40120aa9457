"""The class-conditional drawer against its teachers, per class (docs/pretrain.md).

Usage::

    python benchmarks/drawer_result.py --teachers ../shared/models/sketch-rnn-js \\
        --humans ../shared/data/quickdraw-25 [--drawer default] [--samples 32] \\
        [--images docs/img/drawer] [--seed 0]

Per class: (1) the share of 32 blank-page samples at τ 0.5 that the recogniser calls that
class, for the drawer (``default:CLASS``) and for the class's own teacher, side by side;
(2) the per-step NLL of the class's 25 human drawings under the drawer and under the
teacher (``antyoga``'s humans are ``yoga``); these human drawings are the test set and never
trained on. The teachers are decoders, so their NLL is exact. The drawer is a VAE: ``vinci
score`` scores it as a decoder at the prior mean z = 0 (one z for every drawing, a poor
density); beside that the table gives its importance-weighted estimate of -log p(x)
(Burda et al. 2016, K = 16 posterior samples: the quantity the teacher's figure is), which
is the fair comparison. Writes a grid per class (8 drawer samples over 8 teacher
samples) and an overview grid (4 drawer samples of every class) into ``--images``, and a
markdown table to stdout. Everything is seeded. The drawer samples as ``vinci draw --class``
does: with class guidance against its mean-class model, each class at the model's own
weight (its metadata ``class_guidance``, else ``DEFAULT_GUIDANCE``; ``--guidance W``: one
weight for every class, 0 = plain sampling); the teachers, one class each, sample plainly.
"""

from __future__ import annotations

import argparse
import copy
from pathlib import Path

import numpy as np
import torch

from vinci_cli.creativity.recogniser import load_recogniser
from vinci_cli.model.classes import DEFAULT_GUIDANCE, bind_class, bind_mean_class, class_guidance
from vinci_cli.model.pretrain_data import pad_batch
from vinci_cli.model.sampling import sample
from vinci_cli.model.scoring import sketch_nll
from vinci_cli.model.sketch_rnn_js import read_gen_json
from vinci_cli.model.store import load_model
from vinci_cli.seeding import derive_seed, torch_generator
from vinci_cli.sketch.formats import SketchRecord, read_ndjson
from vinci_cli.sketch.render import write_sketches

HUMAN_FILE = {"antyoga": "yoga"}


def human_file(humans: Path, cls: str) -> Path:
    return humans / f"{HUMAN_FILE.get(cls, cls).replace('_', ' ')}.ndjson"


@torch.no_grad()
def bind_latent(model, z: torch.Tensor):
    """A copy of the conditional ``model`` whose behaviour at z = 0 is the original's at
    ``z``: z's share of the decoder's input and initial-state maps folded into their biases
    (as :func:`bind_class` folds a class), so ``sketch_nll`` scores it at ``z``."""
    bound = copy.deepcopy(model)
    zs = model.config.z_size
    cell, init = bound.decoder.cell, bound.decoder.init
    cell.bias += z @ cell.weight_ih[5 : 5 + zs]
    cell.weight_ih[5 : 5 + zs] = 0.0
    init.bias += init.weight[:, :zs] @ z
    init.weight[:, :zs] = 0.0
    return bound


@torch.no_grad()
def iw_nll(model, sketches: list[np.ndarray], k: int, gen: torch.Generator) -> np.ndarray:
    """Per-step importance-weighted NLL of a VAE (Burda et al. 2016, eq. 8):
    -log (1/K) sum_k p(x|z_k) p(z_k) / q(z_k|x), z_k ~ q(z|x), divided by the n + 1 targets
    of :func:`sketch_nll` (pixel-space densities, the same units as the teachers')."""
    s = model.config.scale_factor
    out = []
    for sk in sketches:
        norm = np.asarray(sk, dtype=np.float32).copy()
        norm[:, :2] /= s
        b = pad_batch([norm], len(norm) + 1)
        mu, presig = model.encode(torch.from_numpy(b.x5), torch.from_numpy(b.lengths))
        mu, presig = mu[0].double(), presig[0].double()
        sigma = torch.exp(0.5 * presig)
        eps = torch.randn(k, mu.shape[0], generator=gen, dtype=torch.float64)
        z = mu + sigma * eps
        steps = len(sk) + 1
        log_px = -sketch_nll([bind_latent(model, zi.float()) for zi in z], [sk])[:, 0] * steps
        log_pz = (-0.5 * (z ** 2 + np.log(2 * np.pi))).sum(dim=1)
        log_qz = (-0.5 * (eps ** 2 + np.log(2 * np.pi)) - 0.5 * presig).sum(dim=1)
        log_w = torch.from_numpy(log_px) + log_pz - log_qz
        out.append(-(torch.logsumexp(log_w, 0) - np.log(k)).item() / steps)
    return np.asarray(out)


def share(recogniser, sketches: list[np.ndarray], cls: str) -> float:
    verdicts = recogniser.classify(sketches)
    return float(np.mean([v.label == cls and v.recognized for v in verdicts]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--teachers", type=Path, required=True)
    ap.add_argument("--humans", type=Path, required=True)
    ap.add_argument("--drawer", default="default")
    ap.add_argument("--samples", type=int, default=32)
    ap.add_argument("--temperature", type=float, default=0.5)
    ap.add_argument("--images", type=Path, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--iw-samples", type=int, default=16)
    ap.add_argument("--guidance", default="own",
                    help="class guidance of the drawer's samples: a weight W for every class "
                    "(0: plain sampling) or 'own', the model's own per-class weights")
    ap.add_argument("--classes", nargs="*", default=None, help="only these (a quick look)")
    ap.add_argument("--recogniser", type=Path, default=None,
                    help="judge with this recogniser folder (default: the embedded one)")
    ap.add_argument("--teacher-again", action="store_true",
                    help="also draw a second, independent set of teacher samples: how often "
                    "the teacher itself reaches its own first share (the per-class "
                    "criterion's noise floor)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    drawer = load_model(args.drawer)
    recogniser = load_recogniser(args.recogniser)
    n_classes = len(drawer.config.classes)
    weights = (class_guidance(drawer, range(n_classes), DEFAULT_GUIDANCE)
               if args.guidance == "own" else [float(args.guidance)] * n_classes)
    guide = bind_mean_class(drawer) if any(weights) else None
    rows, overview, captions, again = [], [], [], []
    for k, cls in enumerate(drawer.config.classes):
        if args.classes and cls not in args.classes:
            continue
        student = bind_class(drawer, k)
        teacher = read_gen_json(args.teachers / f"{cls}.gen.json")
        gen = torch_generator(derive_seed(args.seed, 1, k))
        s_sk = sample(student, args.samples, temperature=args.temperature, generator=gen,
                      guide=guide, guidance=weights[k])
        gen = torch_generator(derive_seed(args.seed, 2, k))
        t_sk = sample(teacher, args.samples, temperature=args.temperature, generator=gen)
        humans = [r.strokes for r in read_ndjson(human_file(args.humans, cls))]
        nll = sketch_nll([student, teacher], humans).mean(axis=1)
        iw = iw_nll(student, humans, args.iw_samples, torch_generator(derive_seed(args.seed, 3, k)))
        rows.append((cls, share(recogniser, s_sk, cls), share(recogniser, t_sk, cls),
                     float(iw.mean()), float(nll[1]), float(nll[0])))
        if args.teacher_again:
            gen = torch_generator(derive_seed(args.seed, 4, k))
            again.append(share(recogniser, sample(teacher, args.samples,
                                                  temperature=args.temperature,
                                                  generator=gen), cls))
        if args.images is not None:
            recs = [SketchRecord(s) for s in s_sk[:8] + t_sk[:8]]
            write_sketches(args.images / f"{cls}.png", recs, columns=8, size=128,
                           captions=[f"drawer {i + 1}" for i in range(8)]
                           + [f"teacher {i + 1}" for i in range(8)], plain=True)
            overview += [SketchRecord(s) for s in s_sk[:4]]
            captions += [cls] * 4
        print(f"{cls}: drawer {rows[-1][1]:.2f} teacher {rows[-1][2]:.2f} "
              f"NLL {rows[-1][3]:.3f} (z=0 {rows[-1][5]:.3f}) vs {rows[-1][4]:.3f}", flush=True)
    if args.images is not None:
        write_sketches(args.images / "overview.png", overview, columns=8, size=128,
                       captions=captions, plain=True)
    print(f"\n{args.samples} blank-page samples per class at τ {args.temperature} (the drawer "
          f"with class guidance {args.guidance}); NLL on the "
          "25 human drawings per class (quickdraw-25, never trained on)\n")
    print("| class | drawer recognised | teacher recognised | drawer NLL (IW) | teacher NLL | "
          "ratio | drawer NLL at z = 0 (`vinci score`) | ratio |")
    print("|---|---|---|---|---|---|---|---|")
    for cls, sd, st, nd, nt, n0 in rows:
        print(f"| {cls} | {sd:.0%} | {st:.0%} | {nd:.3f} | {nt:.3f} | {nd / nt:.3f} | "
              f"{n0:.3f} | {n0 / nt:.3f} |")
    a = np.array([r[1:] for r in rows])
    print(f"| **mean** | {a[:, 0].mean():.0%} | {a[:, 1].mean():.0%} | {a[:, 2].mean():.3f} | "
          f"{a[:, 3].mean():.3f} | {np.mean(a[:, 2] / a[:, 3]):.3f} | {a[:, 4].mean():.3f} | "
          f"{np.mean(a[:, 4] / a[:, 3]):.3f} |")
    print(f"\nclasses where the drawer is recognised at least as often as its teacher: "
          f"{int((a[:, 0] >= a[:, 1]).sum())} of {len(rows)}; NLL within 10 %: "
          f"{int((a[:, 2] <= 1.1 * a[:, 3]).sum())} of {len(rows)} (IW), "
          f"{int((a[:, 4] <= 1.1 * a[:, 3]).sum())} of {len(rows)} (z = 0)")
    if again:
        b = np.asarray(again)
        print("\nthe teacher again (a second, independent set of samples): recognised "
              f"{b.mean():.0%} (first set {a[:, 1].mean():.0%}); at least its first share in "
              f"{int((b >= a[:, 1]).sum())} of {len(rows)} classes; per class "
              + ", ".join(f"{r[0]} {x:.0%}" for r, x in zip(rows, b, strict=True)))


if __name__ == "__main__":
    main()
