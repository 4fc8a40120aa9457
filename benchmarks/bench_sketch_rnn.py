"""Sketch-RNN speed: batched sampling vs a one-sketch numpy loop; scoring under 24 models.

    python benchmarks/bench_sketch_rnn.py [--models DIR] [--threads N]

Everything is measured side by side in one run (the machine is shared and noisy), so the
ratios are the figures to read. Needs the shared sketch-rnn-js models (../shared).
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
import torch

from vinci_cli.model.sampling import sample
from vinci_cli.model.scoring import IncrementalScorer, ScoringBank, sketch_nll
from vinci_cli.model.sketch_rnn import SketchRNN
from vinci_cli.model.sketch_rnn_js import read_gen_json

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_MODELS = ROOT.parent / "shared" / "models" / "sketch-rnn-js"
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "sketch-rnn" / "aaron_sheep.npz"


def numpy_sample_one(model: SketchRNN, rng: np.random.Generator, temperature: float) -> np.ndarray:
    """The baseline: one sketch at a time, a plain numpy LSTM step and MDN draw per row."""
    cfg = model.config
    m = cfg.num_mixture
    wx = model.decoder.cell.weight_ih.detach().numpy()
    wh = model.decoder.cell.weight_hh.detach().numpy()
    b = model.decoder.cell.bias.detach().numpy()
    wo = model.decoder.output.weight.detach().numpy().T.copy()
    bo = model.decoder.output.bias.detach().numpy()
    hidden = wh.shape[0]
    h = np.zeros(hidden, np.float32)
    c = np.zeros(hidden, np.float32)
    x = np.array([0, 0, 1, 0, 0], np.float32)
    soft = 0.5 + 0.5 * temperature
    rows = []
    for _ in range(cfg.max_seq_len):
        g = x @ wx + h @ wh + b
        i, j, f, o = np.split(g, 4)
        c = c / (1 + np.exp(-(f + 1))) + np.tanh(j) / (1 + np.exp(-i))
        h = np.tanh(c) / (1 + np.exp(-o))
        y = h @ wo + bo
        pen_p = np.exp((y[:3] - y[:3].max()) / soft)
        pi, mx, my, lsx, lsy, rr = y[3:].reshape(6, m)
        pi_p = np.exp((pi - pi.max()) / soft)
        k = rng.choice(m, p=pi_p / pi_p.sum())
        pen = rng.choice(3, p=pen_p / pen_p.sum())
        if pen == 2:
            break
        sx, sy, rho = math.exp(lsx[k]) * math.sqrt(temperature), math.exp(lsy[k]), math.tanh(rr[k])
        sy *= math.sqrt(temperature)
        n1, n2 = rng.standard_normal(2)
        dx = mx[k] + sx * n1
        dy = my[k] + sy * (rho * n1 + math.sqrt(1 - rho * rho) * n2)
        x = np.array([dx, dy, pen == 0, pen == 1, 0], np.float32)
        rows.append([dx * cfg.scale_factor, dy * cfg.scale_factor, float(pen == 1)])
    return np.array(rows, np.float32).reshape(-1, 3)


def bench_sampling(model: SketchRNN, n_batch: int, n_loop: int) -> None:
    t0 = time.perf_counter()
    out = sample(model, n_batch, temperature=0.5, generator=torch.Generator().manual_seed(0))
    t_batch = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    loop = [numpy_sample_one(model, rng, 0.5) for _ in range(n_loop)]
    t_loop = time.perf_counter() - t0
    sps_batch, sps_loop = n_batch / t_batch, n_loop / t_loop
    rows_b = np.mean([len(s) for s in out])
    rows_l = np.mean([len(s) for s in loop])
    print(f"sampling ({model.metadata.get('name')}, H={model.config.dec_rnn_size}, tau=0.5):")
    print(
        f"  batched sample(n={n_batch}): {t_batch:.2f} s, {sps_batch:.1f} sketches/s "
        f"(mean {rows_b:.0f} rows)"
    )
    print(
        f"  numpy one-sketch loop (n={n_loop}): {t_loop:.2f} s, {sps_loop:.2f} sketches/s "
        f"(mean {rows_l:.0f} rows)"
    )
    print(f"  ratio: {sps_batch / sps_loop:.1f}x sketches/s")


def _time(fn, repeat: int) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_scoring(models: list[SketchRNN], sketches: list[np.ndarray], repeat: int) -> None:
    one = sketches[:1]
    print(
        f"scoring under {len(models)} models (sketch of {len(one[0])} rows; "
        f"{len(sketches)} sketches for the batch row; best of {repeat}):"
    )
    banks = {
        "stacks of 4, float64 (default)": ScoringBank(models),
        "stacks of 4, float32": ScoringBank(models, dtype=torch.float32),
        "one stack of all, float64": ScoringBank(models, max_stack=len(models)),
    }
    singles = [ScoringBank([m]) for m in models]
    loop = _time(lambda: [b.nll(one) for b in singles], repeat)
    print(f"  per-model loop, float64: {loop * 1e3:.0f} ms per sketch")
    for name, bank in banks.items():
        t = _time(lambda bank=bank: bank.nll(one), repeat)
        print(f"  {name}: {t * 1e3:.0f} ms per sketch ({loop / t:.2f}x the loop)")
    t_many = _time(lambda: banks["stacks of 4, float64 (default)"].nll(sketches), 1)
    t_many_loop = _time(lambda: [b.nll(sketches) for b in singles], 1)
    print(
        f"  {len(sketches)} sketches batched, float64: {t_many / len(sketches) * 1e3:.1f} ms "
        f"per sketch (per-model loop over the batch: "
        f"{t_many_loop / len(sketches) * 1e3:.1f} ms)"
    )
    t_build = _time(lambda: ScoringBank(models), 1)
    print(f"  building the bank (stacking weights): {t_build * 1e3:.0f} ms")
    t_call = _time(lambda: sketch_nll(models, one), 1)
    print(f"  sketch_nll(models, one sketch) incl. building: {t_call * 1e3:.0f} ms")
    rows = one[0]
    for dtype in (torch.float32, torch.float64):
        scorer = IncrementalScorer(ScoringBank(models, dtype=dtype))
        t0 = time.perf_counter()
        for r in rows:
            scorer.score(r)
        per_step = (time.perf_counter() - t0) / len(rows)
        print(
            f"  IncrementalScorer, one row under {len(models)} models, {dtype}: "
            f"{per_step * 1e3:.1f} ms per step"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", type=Path, default=DEFAULT_MODELS)
    parser.add_argument(
        "--threads", type=int, default=None, help="torch threads (default: torch's)"
    )
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--loop", type=int, default=8)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    files = sorted(args.models.glob("*.gen.json"))
    if not files:
        raise SystemExit(f"no .gen.json models in {args.models}")
    models = [read_gen_json(f) for f in files]
    sheep = next((m for m in models if m.metadata.get("name") == "sheep"), models[0])
    bench_sampling(sheep, args.batch, args.loop)
    data = np.load(DEFAULT_DATA, allow_pickle=True, encoding="latin1")["test"]
    sketches = [np.asarray(s, np.float32) for s in data[:64]]
    bench_scoring(models, sketches, args.repeat)


if __name__ == "__main__":
    main()
