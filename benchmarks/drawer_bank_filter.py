"""Filtering a drawer's latent bank by the teacher (docs/pretrain.md, "Stage 2"): for each
class, decode every bank code once at τ 0.5, score the drawing by the class's teacher
(per-step NLL), keep the best ``--keep`` share of the codes, then draw 32 fresh blank-page
samples from all codes and from the kept ones (other seeds than the selection's) and
report the share the recogniser calls their class.

    python benchmarks/drawer_bank_filter.py --teachers ../shared/models/sketch-rnn-js \\
        [--drawer default] [--keep 0.5] [--threads 1]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--teachers", type=Path, required=True)
    ap.add_argument("--drawer", default="default")
    ap.add_argument("--keep", type=float, default=0.5)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from vinci_cli.creativity.recogniser import load_recogniser
    from vinci_cli.model.classes import bind_class
    from vinci_cli.model.sampling import sample
    from vinci_cli.model.scoring import sketch_nll
    from vinci_cli.model.sketch_rnn_js import read_gen_json
    from vinci_cli.model.store import load_model
    from vinci_cli.seeding import derive_seed, torch_generator

    drawer, rec = load_model(args.drawer), load_recogniser()
    bank = drawer.latents
    if bank is None or bank.labels is None:
        raise SystemExit(f"{args.drawer}: no latent bank of classes to filter")
    shares_all, shares_kept = [], []
    for k, cls in enumerate(drawer.config.classes):
        student = bind_class(drawer, k)
        teacher = read_gen_json(args.teachers / f"{cls}.gen.json")
        codes = torch.from_numpy(bank.codes[bank.labels == k])
        drawn = sample(student, len(codes), temperature=0.5, z=codes,
                       generator=torch_generator(derive_seed(9, 1, k)))
        nll = sketch_nll([teacher], drawn)[0]
        kept = codes[np.argsort(nll)[:max(1, int(len(codes) * args.keep))]]
        g = torch.Generator().manual_seed(derive_seed(7, k))
        z_kept = kept[torch.randint(len(kept), (32,), generator=g)]
        z_all = codes[torch.randint(len(codes), (32,), generator=g)]
        for out, z in ((shares_all, z_all), (shares_kept, z_kept)):
            s = sample(student, 32, temperature=0.5, z=z,
                       generator=torch_generator(derive_seed(0, 1, k)))
            out.append(float(np.mean([v.label == cls and v.recognized
                                      for v in rec.classify(s)])))
        print(f"{cls}: all codes {shares_all[-1]:.0%}, kept {shares_kept[-1]:.0%}", flush=True)
    print(f"mean: all codes {np.mean(shares_all):.1%}, best {args.keep:.0%} by the teacher "
          f"{np.mean(shares_kept):.1%}")


if __name__ == "__main__":
    main()
