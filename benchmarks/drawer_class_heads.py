"""Does the drawer lack capacity where the classes part? A full output matrix a class.

Usage::

    python benchmarks/drawer_class_heads.py --init runs/drawer-sharp2 \\
        --data runs/teachers-qd-t06.npz runs/teachers-qd-t04.npz runs/teachers-qd-t04b.npz \\
        [--steps 3600] [--learning-rate 1.51e-4] [--seed 7] [--threads 2]

An experiment, not a Vinci feature (docs/pretrain.md, "Per-class output heads"). The
class-conditional drawer shares one mixture-density head (h → 3 + 6M, Ha & Eck eq. 3–4)
among its 24 classes, where its teachers have one decoder each. This gives each class its
own full correction ``ΔW_c h + Δb_c`` on top of the shared head, started at zero so
step 0 is the shipped model, and trains everything further on the stage-2 data with the
stage-2 schedule continued (``--learning-rate 1.51e-4`` is where stage 2's decayed rate
stood at its last step), ``--steps`` steps. Then each class's head
is folded into an ordinary one-class model (``bind_class`` plus ``ΔW_c``) and 32
blank-page samples a class at τ 0.5 (the seeds of ``drawer_result.py``'s drawer column)
are judged by the embedded recogniser, and one more set for each further
``--sample-seeds`` seed (one set's share is known to about ±2 points). The control is
the same run without heads: three more epochs of stage 2 (``vinci pretrain --resume``).
Low-rank heads are Vinci's own (``vinci pretrain --class-head-rank R``,
:mod:`vinci_cli.model.class_head`); a full matrix a class is over the size budget, so it
lives only here.
Nothing is written but the printout (and ``--images``: 8 samples of every class).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from vinci_cli.creativity.recogniser import load_recogniser
from vinci_cli.model.classes import bind_class
from vinci_cli.model.pretrain import Pretrainer
from vinci_cli.model.pretrain_config import PretrainConfig
from vinci_cli.model.sampling import sample
from vinci_cli.model.sketch_rnn import SketchRNN
from vinci_cli.seeding import derive_seed, torch_generator
from vinci_cli.sketch.formats import SketchRecord
from vinci_cli.sketch.render import write_sketches


class ClassHeads(nn.Module):
    """The shared head plus a full per-class correction, chosen by ``labels`` (set per
    batch), zero at the start."""

    def __init__(self, base: nn.Linear, n_classes: int) -> None:
        super().__init__()
        self.base = base
        self.w = nn.Parameter(torch.zeros(n_classes, base.in_features, base.out_features))
        self.bias = nn.Parameter(torch.zeros(n_classes, base.out_features))
        self.labels: torch.Tensor | None = None

    @property
    def weight(self) -> torch.Tensor:  # SketchRNN.device reads the head's weight
        return self.base.weight

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        lab = self.labels
        d = torch.einsum("bth,bho->bto", h, self.w[lab])
        return self.base(h) + d + self.bias[lab][:, None, :]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--init", type=Path, required=True, help="the stage-2 run (or model) folder")
    ap.add_argument("--data", nargs="+", required=True)
    ap.add_argument("--steps", type=int, default=3600)
    ap.add_argument("--learning-rate", type=float, default=1.51e-4)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--images", type=Path, default=None)
    ap.add_argument("--sample-seeds", type=int, nargs="+", default=[0, 11, 12],
                    help="one set of 32 samples a class per seed (0: drawer_result.py's)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    init = SketchRNN.load(args.init)
    cfg = PretrainConfig(batch_size=100, learning_rate=args.learning_rate, kl_weight=0.5,
                         kl_weight_start=0.5, steps=args.steps, seed=args.seed)
    with tempfile.TemporaryDirectory() as tmp:  # the Pretrainer's folder; nothing is saved
        run = Pretrainer(Path(tmp) / "run", args.data, cfg, init.config, torch.device("cpu"),
                         init=init, init_source=str(args.init))
    model = run.model
    heads = ClassHeads(model.decoder.output, len(model.config.classes))
    model.decoder.output = heads
    shared_losses = model.losses

    def losses(x5, lengths, generator=None, labels=None):
        heads.labels = labels
        return shared_losses(x5, lengths, generator, labels=labels)

    model.losses = losses  # type: ignore[method-assign]
    run.optimizer = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate)
    extra = sum(p.numel() for n, p in heads.named_parameters() if not n.startswith("base."))
    base = sum(p.numel() for p in init.parameters())
    print(f"per-class head parameters: {extra:,} (the model: {base:,})")
    t0 = time.perf_counter()
    for i in range(args.steps):
        out = run.train_step()
        if i % 300 == 0:
            print(i, f"recon {out['recon']:.4f}", f"{time.perf_counter() - t0:.0f} s", flush=True)
    print(f"trained {args.steps} steps in {time.perf_counter() - t0:.0f} s", flush=True)
    model.eval()
    model.decoder.output = heads.base
    model.latents = init.latents
    recogniser = load_recogniser(None)
    records = []
    with torch.no_grad():
        dw = heads.w
        ones = []
        for k in range(len(model.config.classes)):
            one = bind_class(model, k)
            one.decoder.output.weight += dw[k].T
            one.decoder.output.bias += heads.bias[k]
            ones.append(one)
        for seed in args.sample_seeds:
            shares = []
            for k, (cls, one) in enumerate(zip(model.config.classes, ones, strict=True)):
                sk = sample(one, 32, temperature=0.5,
                            generator=torch_generator(derive_seed(seed, 1, k)))
                shares.append(np.mean([v.label == cls and v.recognized
                                       for v in recogniser.classify(sk)]))
                if seed == args.sample_seeds[0]:
                    records += [SketchRecord(s) for s in sk[:8]]
            print(f"sample seed {seed}: recognised {np.mean(shares):.3f}:", ", ".join(
                f"{c} {s:.2f}" for c, s in zip(model.config.classes, shares, strict=True)),
                flush=True)
    if args.images is not None:
        write_sketches(args.images, records, columns=8, size=128, plain=True)


if __name__ == "__main__":
    main()
