"""Recogniser training speed, side by side in one run: an Adam step in fp32 and in bf16.

Usage::

    python benchmarks/recogniser_speed.py [--data TEACHERS.npz] [--threads 2] [--steps 12]

The shipped recogniser's network shape (read from the embedded ``config.json``: its
channels, hidden layer, input channels and outputs), batches of 128 rasters of real
drawings (the teacher samples of ``--data``, else Vinci's seed shapes repeated), one full
Adam step after another — the loop of ``vinci recogniser train``
without the rasterising, which is the same for both — under ``--precision fp32`` and
``--precision bf16`` (:mod:`vinci_cli.precision`). Each path runs ``--steps`` timed steps
after two warm-up steps, in turn, ``--rounds`` rounds; medians and the ratio. Also the
time to rasterise one batch (both channels), to set the steps against.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from vinci_cli.creativity.recogniser import (
    RecogniserNet,
    init_weights,
    load_recogniser,
    n_outputs,
)
from vinci_cli.precision import autocast
from vinci_cli.seeding import torch_generator
from vinci_cli.sketch.labelled import load_labelled
from vinci_cli.sketch.shapes import seed_shape, seed_shape_names

BATCH = 128


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=None, help="a labelled .npz of teacher samples")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--keep-freed-memory", action="store_true",
                    help="first call device.keep_freed_memory (process-wide, so compare "
                    "against a run without it in another process)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    if args.keep_freed_memory:
        from vinci_cli.device import keep_freed_memory

        keep_freed_memory()
    rec = load_recogniser(None)
    if args.data:
        sketches = load_labelled(args.data).train.sketches[:BATCH]
    else:
        shapes = [seed_shape(n) for n in seed_shape_names()]
        sketches = (shapes * (BATCH // len(shapes) + 1))[:BATCH]
    t0 = time.perf_counter()
    x = torch.from_numpy(rec.rasters(sketches))
    raster_s = time.perf_counter() - t0
    n_out = n_outputs(rec.net)  # an ensemble's members share their outputs
    y = torch.from_numpy(np.arange(BATCH) % len(rec.classes))

    def run(precision: str, seed: int) -> float:
        net = RecogniserNet(rec.config, n_out)
        init_weights(net, torch_generator(seed))
        opt = torch.optim.Adam(net.parameters(), lr=2e-3)
        net.train()
        for i in range(args.steps + 2):
            if i == 2:
                t = time.perf_counter()
            with autocast("cpu", precision):
                logits = net(x)
            loss = torch.nn.functional.cross_entropy(logits.float(), y)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        return (time.perf_counter() - t) / args.steps

    times: dict[str, list[float]] = {"fp32": [], "bf16": []}
    for r in range(args.rounds):
        for precision in times:
            times[precision].append(run(precision, r))
    fp32, bf16 = (statistics.median(times[p]) for p in ("fp32", "bf16"))
    print(f"threads {args.threads}, {args.steps} steps x {args.rounds} rounds, batch {BATCH}, "
          f"channels {rec.config.channels}, {rec.config.in_channels} input channel(s), "
          f"{n_out} outputs")
    print("| path | ms a step | sketches/s | × fp32 |")
    print("|---|---:|---:|---:|")
    for name, s in (("fp32", fp32), ("bf16", bf16)):
        print(f"| {name} | {1e3 * s:.0f} | {BATCH / s:.0f} | {fp32 / s:.2f} |")
    print(f"rasterising the batch (both channels, not timed above): {1e3 * raster_s:.0f} ms")


if __name__ == "__main__":
    main()
