"""Speed of the sketch environment, side by side in one run.

    python benchmarks/bench_env.py [--episodes 200] [--encoder-episodes 3] [--threads 1]
                                   [--model default]

1. The env step without an encoder (``encoder="none"``, random actions, black-pixels):
   steps/s, and the median step time at step 1 vs step 200 (the canvas cost must not grow).
2. At 200 strokes: the incremental step vs re-rendering the whole sketch with PIL (what a
   non-incremental env would do per step), on the same sketches.
3. The encoder per step at steps 1/100/200: ``bidirectional`` (the paper's re-encoding) vs
   ``streaming``, with the embedded default model (``--model`` for another; a randomly
   initialised model of SketchRNNConfig's default size when it cannot be loaded).
4. How close the streaming latent is to the exact one (cosine, relative error) per window,
   on random-action episodes and on Vinci doodles fed as seed prefixes.
5. The cost of one reward call (built-ins, and the symmetry plugin when installed).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch
from PIL import Image, ImageDraw

from vinci_cli.model.sketch_rnn import SketchRNN, SketchRNNConfig
from vinci_cli.rl.env import SketchEnv
from vinci_cli.sketch.strokes import stroke3_to_polylines

MAX_STROKES = 200


def _episode_times(env: SketchEnv, rng: np.random.Generator) -> list[float]:
    """Seconds per step of one full random-action episode."""
    env.reset(seed=int(rng.integers(1 << 31)))
    actions = rng.uniform(-1, 1, (MAX_STROKES, 5)).astype(np.float32)
    times = []
    for a in actions:
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(a)
        times.append(time.perf_counter() - t0)
        if terminated or truncated:
            break
    return times


def _pil_rerender(strokes3: np.ndarray, border: int = 50) -> Image.Image:
    """Render the whole sketch from scratch with PIL, 1-pixel lines, cropped plus border."""
    lines = stroke3_to_polylines(strokes3)
    points = np.concatenate(lines) if lines else np.zeros((1, 2), np.float32)
    lo = np.floor(points.min(axis=0) + 0.5)
    hi = np.floor(points.max(axis=0) + 0.5)
    w, h = (hi - lo).astype(int) + 1 + border
    im = Image.new("L", (int(w), int(h)), 255)
    draw = ImageDraw.Draw(im)
    off = lo - border // 2
    for line in lines:
        pts = [tuple(p) for p in (np.floor(line + 0.5) - off).tolist()]
        if len(pts) > 1:
            draw.line(pts, fill=0, width=1)
    return im


def _ms(x: float) -> str:
    return f"{x * 1e3:.3f} ms"


def bench_canvas(episodes: int, rng: np.random.Generator) -> None:
    """Sections 1 and 2: the canvas-only env step and the PIL re-render."""
    env = SketchEnv(encoder="none", reward="black-pixels", end_action="never")
    all_times = []
    t0 = time.perf_counter()
    for _ in range(episodes):
        all_times.append(_episode_times(env, rng))
    wall = time.perf_counter() - t0
    times = np.array(all_times)
    steps = times.size
    first, last = np.median(times[:, 0]), np.median(times[:, -1])
    head, tail = np.median(times[:, :10]), np.median(times[:, -10:])
    print("\n## 1. env step, encoder='none', random actions, reward black-pixels")
    print(f"episodes {episodes} x {MAX_STROKES} steps: {steps / wall:,.0f} steps/s (with resets)")
    print(f"step 1 median {_ms(first)}, step 200 median {_ms(last)}: ratio {last / first:.2f}x")
    print(f"steps 1-10 median {_ms(head)}, steps 191-200 median {_ms(tail)}: {tail / head:.2f}x")

    # 2. the step at 200 strokes vs a full PIL re-render of the same 200-stroke sketch
    pil, pil_np, inc = [], [], []
    for _ in range(min(episodes, 100)):
        times = _episode_times(env, rng)
        inc.append(times[-1])
        s3 = env.stroke3()
        _pil_rerender(s3)  # warm
        t = time.perf_counter()
        _pil_rerender(s3)
        pil.append(time.perf_counter() - t)
        t = time.perf_counter()  # what a re-rendering env needs for the reward: the ink count
        int((np.asarray(_pil_rerender(s3)) == 0).sum())
        pil_np.append(time.perf_counter() - t)
    p, q, i = statistics.median(pil), statistics.median(pil_np), statistics.median(inc)
    print("\n## 2. at 200 strokes: incremental env step vs re-rendering the sketch with PIL")
    print(f"incremental env step (canvas + reward + obs) {_ms(i)}")
    print(f"PIL full re-render {_ms(p)}: the step is {p / i:.0f}x faster")
    print(f"PIL full re-render + ink count from the image {_ms(q)}: {q / i:.0f}x")


def _model(spec: str) -> tuple[SketchRNN, str]:
    try:
        from vinci_cli.model import store

        model = store.load_model(spec)
        if model.encoder is None:
            raise ValueError(f"{spec} has no encoder")
        return model, f"model {spec!r} (enc {model.config.enc_rnn_size}, z {model.config.z_size})"
    except Exception as exc:  # absent in early builds: same size, random weights
        gen = torch.Generator().manual_seed(0)
        with torch.random.fork_rng():
            torch.manual_seed(int(torch.randint(0, 2**31, (1,), generator=gen)))
            model = SketchRNN(SketchRNNConfig(scale_factor=10.0)).eval()
        return model, f"random SketchRNN of the default size (default model: {exc})"


def bench_encoders(episodes: int, rng: np.random.Generator, model: SketchRNN) -> None:
    print("\n## 3. encoder cost per env step (median over episodes)")
    print("| encoder | step 1 | step 100 | step 200 | episode mean |")
    print("| --- | --- | --- | --- | --- |")
    modes = [
        ("none", {"encoder": "none"}),
        ("streaming 16 + 16", {"encoder": "streaming", "stream_window": 16, "stream_head": 16}),
        ("streaming 32 + 32 (default)", {"encoder": "streaming"}),
        ("bidirectional", {"encoder": "bidirectional"}),
    ]
    for label, kw in modes:
        env = SketchEnv(model=model, reward="black-pixels", **kw)
        times = np.array([_episode_times(env, rng) for _ in range(episodes)])
        med = [np.median(times[:, k]) for k in (0, 99, 199)]
        mean = times.mean()
        print(f"| {label} | " + " | ".join(_ms(m) for m in med) + f" | {_ms(mean)} |")


def bench_encoder_calls(model: SketchRNN, rng: np.random.Generator) -> None:
    """Section 3b: one encoder update at a fixed history length, best of 5 x 20 calls (the
    best case is robust to the other jobs on a shared machine)."""
    rows = rng.uniform(-1, 1, (200, 5)).astype(np.float32)
    rows[:, 2:] = np.eye(3, dtype=np.float32)[rng.integers(0, 2, 200)]
    print("\n## 3b. one encoder update at history length n (best of 5 x 20 calls)")
    print("| encoder | n = 1 | n = 100 | n = 200 |")
    print("| --- | --- | --- | --- |")
    for label, kw in (
        ("streaming 32 + 32 (default)", {"encoder": "streaming"}),
        ("bidirectional", {"encoder": "bidirectional"}),
    ):
        enc = SketchEnv(model=model, reward="black-pixels", **kw)._encoder
        cells = []
        for n in (1, 100, 200):
            enc.reset(rows[:n])
            best = float("inf")
            for _ in range(5):
                t = time.perf_counter()
                for _ in range(20):
                    enc._encode()
                best = min(best, (time.perf_counter() - t) / 20)
            cells.append(_ms(best))
        print(f"| {label} | " + " | ".join(cells) + " |")


def _cos(a: np.ndarray, b: np.ndarray) -> float:
    return float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b) + 1e-12))


def bench_agreement(model: SketchRNN, rng: np.random.Generator, episodes: int) -> None:
    z = model.config.z_size
    windows = ((32, 0), (16, 16), (8, 24), (32, 32))  # (newest rows, first rows)
    marks = (1, 50, 100, 200)
    exact_env = SketchEnv(model=model, encoder="bidirectional", reward="black-pixels")
    stream_envs = {
        w: SketchEnv(
            model=model,
            encoder="streaming",
            stream_window=w[0],
            stream_head=w[1],
            reward="black-pixels",
        )
        for w in windows
    }
    cos = {w: {m: [] for m in marks} for w in windows}
    rel = {w: {m: [] for m in marks} for w in windows}
    for _ in range(episodes):
        seed = int(rng.integers(1 << 31))
        actions = rng.uniform(-1, 1, (MAX_STROKES, 5)).astype(np.float32)
        exact_env.reset(seed=seed)
        for env in stream_envs.values():
            env.reset(seed=seed)
        for t, a in enumerate(actions, start=1):
            e = exact_env.step(a)[0][:z]
            for w, env in stream_envs.items():
                s = env.step(a)[0][:z]
                if t in marks:
                    cos[w][t].append(_cos(s, e))
                    rel[w][t].append(float(np.linalg.norm(s - e) / (np.linalg.norm(e) + 1e-12)))
    print("\n## 4a. streaming vs exact latent, random-action episodes (mean cosine / rel. error)")
    print("| newest + first rows | " + " | ".join(f"step {m}" for m in marks) + " |")
    print("| --- | " + " | ".join("---" for _ in marks) + " |")
    for w in windows:
        cells = [f"{np.mean(cos[w][m]):.3f} / {np.mean(rel[w][m]):.3f}" for m in marks]
        print(f"| {w[0]} + {w[1]} | " + " | ".join(cells) + " |")

    # natural drawings: long doodles fed as seeds, latent after the whole prefix
    from vinci_cli.sketch.doodles import make_doodles

    doodles = [d for d in make_doodles(400, np.random.default_rng(0)).sketches if len(d) >= 60]
    print(
        f"\n## 4b. streaming vs exact on {len(doodles[:40])} Vinci doodles (>= 60 rows), "
        "latent of the whole doodle (mean cosine / rel. error)"
    )
    print("| newest + first rows | cosine | rel. error | mean rows |")
    print("| --- | --- | --- | --- |")
    for w, env in stream_envs.items():
        cs, rs = [], []
        for d in doodles[:40]:
            e = exact_env.reset(options={"seed_strokes": d})[0][:z]
            s = env.reset(options={"seed_strokes": d})[0][:z]
            cs.append(_cos(s, e))
            rs.append(float(np.linalg.norm(s - e) / (np.linalg.norm(e) + 1e-12)))
        rows = np.mean([len(d) for d in doodles[:40]])
        print(f"| {w[0]} + {w[1]} | {np.mean(cs):.3f} | {np.mean(rs):.3f} | {rows:.0f} |")


def bench_rewards(rng: np.random.Generator, episodes: int = 20) -> None:
    """Section 5: the cost of one reward call on a 200-stroke random sketch."""
    from vinci_cli.rewards import load_reward, reward_names

    env = SketchEnv(encoder="none", reward="black-pixels")
    sketches = []
    for _ in range(episodes):
        _episode_times(env, rng)
        sketches.append(env.stroke3())
    from vinci_cli.rewards import Sketch

    views = [Sketch.from_strokes(s3) for s3 in sketches]
    area = np.median([v.bbox.area for v in views if v.bbox is not None])
    print(f"\n## 5. reward call on 200-stroke random sketches (median ink bbox {area:.0f} px)")
    print("| reward | per call |")
    print("| --- | --- |")
    for name in ("pixels", "black-pixels", "symmetry"):
        if name not in reward_names():
            continue
        reward = load_reward(name)
        reward(views[0])  # warm
        times = []
        for v in views:
            t = time.perf_counter()
            reward(v)
            times.append(time.perf_counter() - t)
        print(f"| {name} | {_ms(statistics.median(times))} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=200, help="canvas-only episodes")
    ap.add_argument("--encoder-episodes", type=int, default=3, help="episodes per encoder")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (0 = leave)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--model", default="default", help="model for sections 3-4 (store spec)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    rng = np.random.default_rng(args.seed)
    print(f"torch threads: {torch.get_num_threads()}")
    bench_canvas(args.episodes, rng)
    model, what = _model(args.model)
    print(f"\nmodel: {what}")
    bench_encoders(args.encoder_episodes, rng, model)
    bench_encoder_calls(model, rng)
    bench_agreement(model, rng, args.encoder_episodes)
    bench_rewards(rng)


if __name__ == "__main__":
    main()
