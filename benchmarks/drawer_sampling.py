"""Sampling checks of the embedded drawer (docs/pretrain.md, docs/benchmarks.md).

1. Blank page, per class, 32 samples at τ 0.5 with z drawn from N(0, s²·I) for each
   ``--z-scales`` s, and from the model's latent bank (posterior means, model/latents.py;
   with ``--bank-data FILE.npz ...`` also from banks of 256 drawings a class fitted on each
   labelled set): the share the recogniser calls its class.
2. Continuing the battery's figures (Form B, 4 samples each at τ 0.5, 60 new rows at most)
   as before the decoder view (seed and class fit read as drawn), with only the class fit
   on the view, and as now (both RDP-simplified, ``SEED_EPSILON``): the figures that get
   any new rows, the samples that add nothing, and the mean rows.
3. Continuing the battery's figures, 32 samples each at τ 0.5 (40 new rows at most), z
   from the latent bank and from the prior N(0, I): the share recognised (any class, and as
   the class the drawer was asked for); with ``--guidance W ...`` the bank's row again with
   class guidance W, or ``own``: each continuation at the model's own weight for the class
   it draws (what ``vinci draw --seed-shape`` does with a class-conditional model).
4. The same continuations with the bank code chosen by how well it explains the seed: the
   code of the class with the highest log-likelihood of the seed's rows (its decoder view,
   teacher-forced), or one drawn with probability ∝ that likelihood (a posterior over the
   bank's codes given the seed).

    python benchmarks/drawer_sampling.py [--drawer default] [--bank-data runs/teachers-qd.npz ...] \
        [--guidance 1]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--z-scales", type=float, nargs="+", default=[0.0, 0.5, 1.0])
    ap.add_argument("--bank-data", type=str, nargs="*", default=[])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--drawer", default="default", help="model to check (default: embedded)")
    ap.add_argument("--guidance", nargs="*", default=[],
                    help="also continue the battery with class guidance W, or 'own' (the "
                    "model's own weight per class; section 3)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from vinci_cli.creativity.items import battery, battery_starts
    from vinci_cli.creativity.recogniser import load_recogniser
    from vinci_cli.model.classes import (
        DEFAULT_GUIDANCE,
        bind_mean_class,
        choose_labels,
        class_guidance,
        fit_labels,
    )
    from vinci_cli.model.latents import fit_from_labelled
    from vinci_cli.model.sampling import SEED_EPSILON, sample
    from vinci_cli.model.store import load_model
    from vinci_cli.seeding import make_rng, torch_generator
    from vinci_cli.sketch.labelled import load_labelled
    from vinci_cli.sketch.shapes import seed_spec

    model, rec = load_model(args.drawer), load_recogniser()
    classes = list(model.config.classes)
    bank = model.latents

    def blank_share(z_scale: float | None) -> float:
        shares = []
        for i, c in enumerate(classes):
            z = None
            if z_scale is not None:
                z = (torch.randn(32, model.config.z_size, generator=torch.Generator(
                    ).manual_seed(1000 + i)) * z_scale).numpy()
            drawn = sample(model, 32, temperature=0.5, z=z, labels=i,
                           generator=torch_generator(i))
            shares.append(np.mean([v.label == c and v.recognized for v in rec.classify(drawn)]))
        return float(np.mean(shares))

    for s in args.z_scales:
        print(f"z ~ N(0, {s}²I): recognised as its class {blank_share(s):.1%} (mean of "
              f"{len(classes)} classes)")
    if bank is not None:
        print(f"z from the model's latent bank: {blank_share(None):.1%}")
    for path in args.bank_data:
        model.latents = fit_from_labelled(model, load_labelled(path), 256, make_rng(0))
        print(f"z from a bank of 256 a class of {path}: {blank_share(None):.1%}")
    model.latents = bank
    # before the decoder view: the seed and its class fit both read as drawn
    for name, eps, raw_fit in (("as drawn, class fit as drawn (before)", 0.0, True),
                               ("as drawn, class fit on the view", 0.0, False),
                               ("decoder view (now)", SEED_EPSILON, False)):
        added, rows = 0, []
        for item in battery("B"):
            labels = ([fit_labels(model, item.seed)] * 4 if raw_fit else
                      choose_labels(model, item.seed, 4, np.random.default_rng(0)))
            drawn = sample(model, 4, seed_strokes=item.seed, temperature=0.5, labels=labels,
                           max_len=60, generator=torch_generator(0), seed_epsilon=eps)
            new = [len(d) - len(item.seed) for d in drawn]
            added += any(new)
            rows += new
        empty = sum(n == 0 for n in rows)
        print(f"seed {name}: {empty} of {len(rows)} samples add nothing; {added} of "
              f"{len(battery('B'))} figures get new rows; mean {np.mean(rows):.1f} new rows")
    figures = [seed_spec(s) for s in battery_starts() if s != "blank"]
    runs = [("latent bank", bank, 0.0), ("prior N(0, I)", None, 0.0)]
    runs += [(f"latent bank, guidance {w}", bank, w if w == "own" else float(w))
             for w in args.guidance]
    for name, latents, w in runs:
        model.latents = latents
        guide = bind_mean_class(model) if w else None
        seen, right = [], []
        for i, fig in enumerate(figures):
            labels = choose_labels(model, fig, 32, make_rng(i))
            weights = (class_guidance(model, labels, DEFAULT_GUIDANCE) if w == "own"
                       else float(w))
            drawn = sample(model, 32, seed_strokes=fig, labels=labels, temperature=0.5,
                           max_len=40, generator=torch_generator(i), guide=guide,
                           guidance=weights)
            verdicts = rec.classify(drawn)
            seen += [v.recognized for v in verdicts]
            right += [v.recognized and v.label == classes[k]
                      for v, k in zip(verdicts, labels, strict=True)]
        print(f"battery continuations, z from the {name}: {np.mean(seen):.1%} of {len(seen)} "
              f"recognised, {np.mean(right):.1%} as the class asked for")
    model.latents = bank
    if bank is not None:
        for rule in ("best", "posterior"):
            seen = []
            for i, fig in enumerate(figures):
                labels = choose_labels(model, fig, 32, make_rng(i))
                z = _codes_for_seed(model, fig, labels, rule, make_rng(100 + i))
                drawn = sample(model, 32, seed_strokes=fig, labels=labels, temperature=0.5,
                               z=z, max_len=40, generator=torch_generator(i))
                seen += [v.recognized for v in rec.classify(drawn)]
            print(f"battery continuations, the bank code that explains the seed ({rule}): "
                  f"{np.mean(seen):.1%} of {len(seen)} recognised")


@torch.no_grad()
def _seed_log_likelihood(model, seed: np.ndarray, label: int) -> tuple[np.ndarray, np.ndarray]:
    """log p(seed rows | code, class) for every bank code of the class (Ha & Eck eqs. 9–10,
    the seed teacher-forced as the decoder reads it), and the codes."""
    from vinci_cli.model.mixture import offset_log_density
    from vinci_cli.model.sampling import decoder_view
    from vinci_cli.sketch.strokes import normalise, stroke3_to_stroke5

    codes = torch.as_tensor(np.asarray(model.latents.of_class(label).codes), dtype=torch.float32)
    k = codes.shape[0]
    rows = stroke3_to_stroke5(normalise(decoder_view(seed), model.config.scale_factor), end=False)
    target = torch.as_tensor(np.asarray(rows), dtype=torch.float32)
    start = torch.tensor([[0.0, 0.0, 1.0, 0.0, 0.0]])
    inputs = torch.cat([start, target[:-1]])[None].expand(k, -1, -1)
    y, _ = model.decode(inputs, model.condition(codes, torch.full((k,), label)))
    tg = target[None].expand(k, -1, -1)
    log_p = offset_log_density(y, tg[..., 0], tg[..., 1], model.config.num_mixture)
    pen = torch.log_softmax(y[..., :3], -1).gather(-1, tg[..., 2:5].argmax(-1)[..., None])[..., 0]
    return (log_p + pen).sum(1).numpy(), codes.numpy()


def _codes_for_seed(model, seed: np.ndarray, labels: list[int], rule: str,
                    rng: np.random.Generator) -> np.ndarray:
    z = np.zeros((len(labels), model.config.z_size), dtype=np.float32)
    fits: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for b, label in enumerate(labels):
        if label not in fits:
            fits[label] = _seed_log_likelihood(model, seed, label)
        ll, codes = fits[label]
        if rule == "best":
            z[b] = codes[int(np.argmax(ll))]
        else:
            w = np.exp(ll - ll.max())
            z[b] = codes[rng.choice(len(w), p=w / w.sum())]
    return z


if __name__ == "__main__":
    main()
