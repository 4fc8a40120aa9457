"""Pre-training speed, side by side in one run: sketches/s of four batching/LSTM paths.

Usage::

    python benchmarks/pretrain_speed.py --data TEACHERS.npz [--threads 2] [--steps 12] \
        [--dec-rnn-size 512]

On the distillation data (``vinci pretrain-data``) at the embedded default's sizes
(enc 128, dec 512, z 64, class 32; ``--dec-rnn-size 384`` for the default before
2026-12-22), one optimizer step after another:

- ``nmax-loop``:   random batches padded to N_max, the Python step loop (the paper's way);
- ``bucket-loop``: length-bucketed batches padded to their own longest sketch, step loop;
- ``bucket-fused``: length buckets and torch's fused LSTM kernel (what ``vinci pretrain``
  does with recurrent dropout off);
- ``bucket-fused-bf16``: the same under bfloat16 autocast (``vinci pretrain --precision
  bf16``: matmuls and the LSTM in bf16, the loss in fp32).

Each variant runs the same number of steps after two warm-up steps, in turn, three rounds;
the median is reported with its ratio to ``nmax-loop``, and the useful FLOP rate (the
matmuls of the real rows only, forward + backward ≈ 3× forward) against the machine's own
measured matmul peak at the same thread count (fp32, and bf16 for the bf16 path).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from vinci_cli.model import lstm
from vinci_cli.model import pretrain_data as PD
from vinci_cli.model.pretrain import _build_model, batch_losses
from vinci_cli.model.pretrain_config import PretrainConfig
from vinci_cli.model.sketch_rnn import SketchRNNConfig
from vinci_cli.precision import autocast


def matmul_peak(dtype: torch.dtype = torch.float32) -> float:
    """GFLOP/s of a 1024² matmul in ``dtype`` (best of 10)."""
    a, b = torch.randn(1024, 1024, dtype=dtype), torch.randn(1024, 1024, dtype=dtype)
    best = float("inf")
    for _ in range(10):
        t = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t)
    return 2 * 1024**3 / best / 1e9


def row_flops(c: SketchRNNConfig) -> float:
    """Forward matmul FLOPs of one stroke row (encoder both ways, decoder, MDN head)."""
    enc = 2 * 2 * (5 + c.enc_rnn_size) * 4 * c.enc_rnn_size
    dec = 2 * (5 + c.cond_size + c.dec_rnn_size) * 4 * c.dec_rnn_size
    return enc + dec + 2 * c.dec_rnn_size * c.output_size


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--dec-rnn-size", type=int, default=512)
    ap.add_argument("--keep-freed-memory", action="store_true",
                    help="first call device.keep_freed_memory (process-wide, so compare "
                    "against a run without it in another process)")
    ap.add_argument("--paths", nargs="+", default=None, help="only these paths")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    if args.keep_freed_memory:
        from vinci_cli.device import keep_freed_memory

        keep_freed_memory()
    prep = PD.prepare(PD.load_data(args.data), 250, 1000.0)
    train, labels = prep.splits.train, prep.splits.labels[0]
    lengths = np.array([len(s) for s in train], dtype=np.int64)
    cfg = PretrainConfig()
    base = dict(enc_rnn_size=128, dec_rnn_size=args.dec_rnn_size, z_size=64, class_size=32,
                classes=prep.splits.classes, scale_factor=prep.scale_factor,
                max_seq_len=prep.max_len)

    def run(name: str, steps: int, seed: int) -> tuple[float, float]:
        fused = "fused" in name
        bf16 = name.endswith("bf16")
        mc = SketchRNNConfig(recurrent_dropout_keep_prob=1.0, **base)
        model = _build_model(mc, 0)
        opt = torch.optim.Adam(model.parameters())
        pool = 1 if name.startswith("nmax") else cfg.length_pool
        batches = PD.epoch_batches(seed, 0, lengths, cfg.batch_size, pool)
        original = lstm.LSTMCell.fusable
        if not fused:
            lstm.LSTMCell.fusable = property(lambda self: False)  # type: ignore[assignment]
        try:
            n = rows = 0
            t0 = 0.0
            for i, idx in enumerate(batches[: steps + 2]):
                if i == 2:
                    t0, n, rows = time.perf_counter(), 0, 0
                b = PD.make_batch(train, idx, prep.max_len, cfg, np.random.default_rng(i), labels)
                if name.startswith("nmax"):
                    b = PD.pad_batch([train[int(k)] for k in idx], prep.max_len)._replace(
                        labels=labels[idx])
                with autocast("cpu", "bf16" if bf16 else "fp32"):
                    out = batch_losses(model, b, prep.max_len, torch.device("cpu"),
                                       torch.Generator().manual_seed(i))
                    loss = out.recon + 0.5 * out.kl
                opt.zero_grad()
                loss.backward()
                opt.step()
                n += len(idx)
                rows += int(b.lengths.sum())
            dt = time.perf_counter() - t0
        finally:
            lstm.LSTMCell.fusable = original  # type: ignore[assignment]
        return n / dt, 3 * row_flops(mc) * rows / dt / 1e9

    peak = {"fp32": matmul_peak(), "bf16": matmul_peak(torch.bfloat16)}
    names = args.paths or ["nmax-loop", "bucket-loop", "bucket-fused", "bucket-fused-bf16"]
    results: dict[str, list[tuple[float, float]]] = {k: [] for k in names}
    for r in range(args.rounds):
        for name in names:
            results[name].append(run(name, args.steps, r))
    ref = statistics.median(s for s, _ in results[names[0]])
    print(f"threads {args.threads}, {args.steps} steps x {args.rounds} rounds, "
          f"batch {cfg.batch_size}, dec {args.dec_rnn_size}; matmul peak fp32 "
          f"{peak['fp32']:.1f}, bf16 {peak['bf16']:.1f} GFLOP/s")
    print(f"| path | sketches/s | × {names[0]} | useful GFLOP/s | % of matmul peak |")
    print("|---|---|---|---|---|")
    for name in names:
        sps = statistics.median(s for s, _ in results[name])
        gf = statistics.median(g for _, g in results[name])
        top = peak["bf16" if name.endswith("bf16") else "fp32"]
        print(f"| {name} | {sps:.0f} | {sps / ref:.2f} | {gf:.1f} | {100 * gf / top:.0f} % |")


if __name__ == "__main__":
    main()
