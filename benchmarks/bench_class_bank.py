"""The likelihood fit over a class model's classes: one shared matrix against stacked
copies, side by side in one run.

    nice python benchmarks/bench_class_bank.py [--rounds 5] [--threads 1]

``fit_labels`` / ``class_fits`` (the studio's turn with no class named, a seeded `vinci
draw` with no class, the idea agent's fits) score a drawing under every class of the
embedded default as a :class:`~vinci_cli.model.scoring.ScoringBank` of ``all_classes``.
The bound classes share their decoder matrices; the bank stores them once and runs one GEMM
a step (``share_matrices=True``, the default) or, as before, stacks a copy a class in
groups of four. Times (best of ``--rounds``, in turn) for one 60-row drawing (the studio's
``FIT_ROWS``) and for 48 blank-page drawings of up to 40 rows (one idea-agent batch), in
float32 and float64, with the largest difference between the two paths' NLLs.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from vinci_cli.model.classes import all_classes
from vinci_cli.model.sampling import sample
from vinci_cli.model.scoring import ScoringBank
from vinci_cli.model.store import load_model
from vinci_cli.seeding import torch_generator


def best_time(bank: ScoringBank, sketches: list[np.ndarray], rounds: int
              ) -> tuple[float, np.ndarray]:
    best, out = float("inf"), np.zeros(0)
    for _ in range(rounds):
        t = time.perf_counter()
        out = bank.nll(sketches)
        best = min(best, time.perf_counter() - t)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    model = load_model("default")
    classes = all_classes(model)
    n = len(model.config.classes)
    long = sample(model, 1, labels=[0], temperature=0.5, max_len=200,
                  generator=torch_generator(0))[0]
    sets = {
        "one drawing, its last 60 rows": [long[-60:]],
        "48 drawings of <= 40 rows": sample(model, 48, labels=[k % n for k in range(48)],
                                            temperature=0.5, max_len=40,
                                            generator=torch_generator(1)),
    }
    print(f"default: {n} classes, decoder {model.config.dec_rnn_size}; "
          f"{args.threads} thread(s), best of {args.rounds}")
    print("| drawings | dtype | stacked copies (before) ms | one shared matrix ms | speed-up "
          "| max NLL difference |")
    print("|---|---|---:|---:|---:|---:|")
    for dtype in (torch.float32, torch.float64):
        shared = ScoringBank(classes, dtype=dtype)
        stacked = ScoringBank(classes, dtype=dtype, share_matrices=False)
        for name, sketches in sets.items():
            t_old, a = best_time(stacked, sketches, args.rounds)
            t_new, b = best_time(shared, sketches, args.rounds)
            print(f"| {name} | {str(dtype)[6:]} | {t_old * 1e3:.0f} | {t_new * 1e3:.0f} | "
                  f"{t_old / t_new:.2f}x | {np.abs(a - b).max():.1e} |", flush=True)


if __name__ == "__main__":
    main()
