"""Pre-training speed: training sketches/s on the CPU, side by side in one run.

Times full optimizer steps (augmented batch, forward, backward, clip, Adam) of
:class:`vinci_cli.model.pretrain.Pretrainer` on Vinci's doodles at two model sizes — the paper's
(enc 256, dec 512, z 128, batch 100) and the embedded default's (enc 128, dec 256, z 64) —
and, at the paper's size, with plain random batches (``length_pool=1``, every batch padded
to N_max) against the default length-pooled batches.

    python benchmarks/bench_pretrain.py [--steps 3] [--threads 1] [--data FILE.npz]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from vinci_cli.model.pretrain import Pretrainer
from vinci_cli.model.pretrain_config import PretrainConfig
from vinci_cli.model.pretrain_data import Splits, load_data
from vinci_cli.model.sketch_rnn import SketchRNNConfig
from vinci_cli.sketch.doodles import make_doodles

SIZES = {
    "paper (enc 256, dec 512, z 128)": SketchRNNConfig(),
    "embedded (enc 128, dec 256, z 64)": SketchRNNConfig(
        enc_rnn_size=128,
        dec_rnn_size=256,
        z_size=64,
        max_seq_len=150,
        recurrent_dropout_keep_prob=1.0,
    ),
}


def time_steps(run: Pretrainer, steps: int) -> float:
    """Seconds per optimizer step (after one warm-up step)."""
    run.train_step()
    start = time.perf_counter()
    for _ in range(steps):
        run.train_step()
    return (time.perf_counter() - start) / steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3, help="timed steps per configuration")
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    ap.add_argument("--batch-size", type=int, default=100)
    ap.add_argument("--data", default=None, help="a .npz instead of generated doodles")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    if args.data:
        splits = load_data(args.data)
        source = args.data
    else:
        d = make_doodles(2100, np.random.default_rng(0)).sketches
        splits, source = Splits(d[:2000], d[2000:], []), "2000 generated doodles"
    lengths = np.array([len(s) for s in splits.train])
    print(
        f"data: {source}; rows per sketch median {np.median(lengths):.0f}, "
        f"max {lengths.max()}; batch {args.batch_size}; torch threads {args.threads}; "
        f"{args.steps} timed steps each"
    )

    results: dict[str, float] = {}
    for label, model_cfg in SIZES.items():
        pools = (20, 1) if label.startswith("paper") else (20,)
        for pool in pools:
            cfg = PretrainConfig(batch_size=args.batch_size, steps=args.steps + 1, length_pool=pool)
            run = Pretrainer(
                "/tmp/vinci-bench-pretrain",
                "bench",
                cfg,
                model_cfg,
                torch.device("cpu"),
                splits=splits,
            )
            dt = time_steps(run, args.steps)
            name = f"{label}, {'length-pooled' if pool > 1 else 'random'} batches"
            results[name] = args.batch_size / dt
            print(
                f"{name:62s} {dt:6.2f} s/step  {args.batch_size / dt:7.1f} sketches/s", flush=True
            )
    names = list(results)
    print(
        f"ratio embedded / paper (pooled): {results[names[2]] / results[names[0]]:.2f}x; "
        f"paper pooled / random batches: {results[names[0]] / results[names[1]]:.2f}x"
    )


if __name__ == "__main__":
    main()
