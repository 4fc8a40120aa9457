"""The paper's two experiments, reproduced: DDPG on `pixels` and on `black-pixels`.

For each reward and seed this trains a run (``vinci_cli.rl.trainer.train``, the same code as
``vinci train``) and reports the final-episode reward, the first episode whose final reward
reaches 0.9, the greedy target-actor evaluation and what the learned sketch is (bounding box,
ink, orientation). The bar (issue #4): at least 4 of 5 seeds reach ≥ 0.9 within the episode
budget (pixels 20, black-pixels 100) and the greedy evaluation is ≥ 0.9 too.

Writes, under ``--out`` (default ``docs/img``): ``paper-<reward>-curves.png`` (final reward per
episode, one line per seed; the paper's figures 7b/8b) and ``paper-<reward>-sketches.png`` (each
seed's greedy sketch drawn by ``vinci_cli.sketch.render``; figures 7a/8a),
``paper-<reward>-canvas.png`` (the same episodes as the env's canvas, i.e. the ink the reward
counted), plus ``--json`` results. Runs go under ``--runs``. Each experiment starts from
``configs/paper-<reward>.toml`` where there is one (``black-pixels``: a stronger offset
penalty), then the budget and seed.

    nice -n 5 python benchmarks/paper_results.py --seeds 0 1 2 3 4 [--rewards pixels black-pixels]
    python benchmarks/paper_results.py --reuse ...   # figures and table from finished runs
"""

from __future__ import annotations

import argparse
import io
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from vinci_cli import fileio
from vinci_cli.rl.trainer import (
    TrainConfig,
    load_agent,
    load_toml_config,
    merge_config,
    read_metrics,
    train,
)

EPISODES = {"pixels": 20, "black-pixels": 100}
CONFIGS = Path(__file__).resolve().parent.parent / "configs"
"""``paper-<reward>.toml`` here is the experiment's configuration (as ``vinci train --config``)."""


def describe(strokes: np.ndarray) -> dict[str, Any]:
    """What a stroke-3 sketch is: ink bbox, ink pixels, pen-down rows, a shape word."""
    from vinci_cli.sketch.view import Sketch

    sk = Sketch.from_strokes(strokes)
    ink = int(sk.ink_pixels)
    box = sk.bbox
    if ink == 0 or box is None:
        return {"shape": "empty", "ink_pixels": 0, "width": 0, "height": 0}
    w, h = int(box.width), int(box.height)
    if w <= 2 and h <= 2:
        shape = "dot"
    elif min(w, h) == 1:
        shape = "horizontal line" if w > h else "vertical line"
    elif ink <= 1.2 * max(w, h) and min(w, h) >= 0.5 * max(w, h):
        shape = "diagonal line"
    elif ink <= 1.2 * max(w, h):
        shape = "slanted line"
    else:
        shape = "scribble"
    down = int((strokes[:-1, 2] == 0).sum()) if len(strokes) > 1 else 0
    return {"shape": shape, "ink_pixels": ink, "width": w, "height": h, "pen_down_rows": down}


def canvas_grid(canvases: list[np.ndarray], cell: int = 200) -> bytes:
    """The env's canvases (ink bbox + border, 1-px lines thickened to stay visible when
    shrunk) side by side as one PNG."""
    from PIL import Image, ImageFilter, ImageOps

    tiles = []
    for gray in canvases:
        img = Image.fromarray(gray).filter(ImageFilter.MinFilter(3))
        img.thumbnail((cell - 8, cell - 8), Image.Resampling.LANCZOS)
        tiles.append(ImageOps.expand(ImageOps.pad(img, (cell - 8, cell - 8), color=255), 4,
                                     fill=200))
    out = Image.new("L", (cell * len(tiles), cell), 255)
    for i, t in enumerate(tiles):
        out.paste(t, (i * cell, 0))
    buf = io.BytesIO()
    out.save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def plot_curves(path: Path, reward: str, curves: dict[int, list[float]], budget: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.2), dpi=100)
    for seed, ys in sorted(curves.items()):
        ax.plot(range(1, len(ys) + 1), ys, lw=1.1, label=f"seed {seed}")
    ax.axhline(0.9, color="gray", ls="--", lw=0.8)
    ax.set_xlim(1, budget)
    ax.set_ylim(-1.05, 1.05)
    ax.set_xlabel("episode")
    ax.set_ylabel("final reward")
    ax.set_title(f"DDPG on {reward}: final reward per episode", fontsize=9)
    ax.legend(fontsize=7, ncol=3, loc="lower right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    fileio.write_bytes(path, buf.getvalue())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rewards", nargs="+", default=list(EPISODES))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--episodes", type=int, default=None, help="override the budgets")
    ap.add_argument("--runs", type=Path, default=Path("runs/paper"))
    ap.add_argument("--out", type=Path, default=Path("docs/img"))
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--model", default=None, help="encoder model for the env (default model)")
    ap.add_argument("--reuse", action="store_true",
                    help="take finished runs in --runs as they are (re-plot, re-tabulate)")
    args = ap.parse_args()

    import torch

    # greedy rollouts are sensitive to float summation order: use the training thread count
    torch.set_num_threads(args.threads)
    results: list[dict[str, Any]] = []
    for reward in args.rewards:
        budget = args.episodes or EPISODES.get(reward, 100)
        curves: dict[int, list[float]] = {}
        sketches, canvases = [], []
        for seed in args.seeds:
            run_dir = args.runs / f"{reward}-seed{seed}"
            env = {"model": args.model} if args.model else {}
            toml = CONFIGS / f"paper-{reward}.toml"
            base = load_toml_config(toml) if toml.is_file() else TrainConfig()
            cfg = merge_config(base, {"reward": reward, "episodes": budget,
                                               "seed": seed, "threads": args.threads,
                                               "env_options": env, "device": "cpu"}, {})
            if (run_dir / "summary.json").exists() and args.reuse:
                done = json.loads((run_dir / "summary.json").read_text())
                curve = [float(r["final_reward"]) for r in read_metrics(run_dir / "metrics.csv")]
                final, first = done["final_reward"], done["episodes_to_threshold"]
                evaluation, wall = done["eval_reward"], done["wall_s"]
            else:
                t0 = time.perf_counter()
                curve = []
                summary = train(cfg, run_dir, lambda st, c=curve: c.append(st.final_reward))
                wall = time.perf_counter() - t0
                final, first = summary.final_reward, summary.episodes_to_threshold
                evaluation = summary.eval_reward
            curves[seed] = curve
            agent = load_agent(run_dir)
            env = agent.make_env(env_options={**agent.config.env_options,
                                              "render_mode": "rgb_array"})
            fresh = agent.episode(env, seed=0)  # the greedy episode again, in this process
            strokes = fresh.strokes
            canvases.append(env.render()[:, :, 0])  # what the reward saw: the env's own ink
            env.close()
            sketches.append(strokes)
            row = {"reward": reward, "seed": seed, "episodes": budget,
                   "final_reward": final, "episodes_to_0.9": first,
                   "eval_reward": evaluation, "fresh_eval": fresh.final_reward,
                   "wall_s": round(wall, 1),
                   "sketch": describe(strokes), "run_dir": str(run_dir)}
            results.append(row)
            print(json.dumps(row), flush=True)
        args.out.mkdir(parents=True, exist_ok=True)
        plot_curves(args.out / f"paper-{reward}-curves.png", reward, curves, budget)
        from vinci_cli.sketch.render import write_sketches

        write_sketches(args.out / f"paper-{reward}-sketches.png", sketches)
        fileio.write_bytes(args.out / f"paper-{reward}-canvas.png", canvas_grid(canvases))
        ok = [r for r in results if r["reward"] == reward
              and (r["final_reward"] or -1) >= 0.9 and (r["eval_reward"] or -1) >= 0.9]
        print(f"{reward}: {len(ok)}/{len(args.seeds)} seeds reach final ≥ 0.9 and greedy "
              f"eval ≥ 0.9 within {budget} episodes", flush=True)
    if args.json:
        fileio.write_json(args.json, results)
    print("| reward | seed | final reward | episodes to 0.9 | greedy eval | sketch | wall s |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in results:
        sk = r["sketch"]
        print(f"| {r['reward']} | {r['seed']} | {r['final_reward']:+.3f} | "
              f"{r['episodes_to_0.9'] or '—'} | {r['eval_reward']:+.3f} | {sk['shape']} "
              f"{sk.get('width', 0)}×{sk.get('height', 0)} px, {sk['ink_pixels']} ink | "
              f"{r['wall_s']} |")


if __name__ == "__main__":
    main()
