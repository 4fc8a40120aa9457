"""The paper's two experiments, reproduced: DDPG on `pixels` and on `black-pixels`.

For each reward this runs one sweep over the seeds on local Ray (``vinci_cli.rl.sweep``, the
engine of ``vinci sweep``; each trial is the run ``vinci train`` would train, under
``--runs/REWARD/trials/``; a second call finishes an interrupted sweep) and reports the
final-episode reward, the first episode whose final reward
reaches 0.9, the greedy target-actor evaluations (the best one, whose actor is the run's
``best`` checkpoint, and the last one) and what the learned sketch is (bounding box, ink,
orientation). The bar (issue #4): at least 4 of 5 seeds reach ≥ 0.9 within the episode
budget (pixels 20, black-pixels 100) and the greedy evaluation is ≥ 0.9 too.

Writes, under ``--out`` (default ``docs/img``): ``paper-<reward>-curves.png`` (final reward per
episode, one line per seed; the paper's figures 7b/8b) and ``paper-<reward>-sketches.png`` (each
seed's greedy sketch drawn by ``vinci_cli.sketch.render``; figures 7a/8a),
``paper-<reward>-canvas.png`` (the same episodes as the env's canvas, i.e. the ink the reward
counted), plus ``--json`` results. Sweeps go under ``--runs``. Each trial is configured as
``vinci train --reward R --episodes N --seed S --threads T --device cpu`` resolves it: the
defaults, then the reward's preset (``black-pixels``: whole-pixel offsets, per-step score
changes, offset σ 0.016, offset penalty 3.0; ``vinci rewards show black-pixels``), then
those flags. ``configs/paper-<reward>.toml`` only writes the same values out; it is not read.

    nice -n 5 python benchmarks/paper_results.py --seeds 0 1 2 3 4 [--rewards pixels black-pixels]
    python benchmarks/paper_results.py --reuse ...   # figures and table from finished sweeps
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
from vinci_cli._register import ENV_ID
from vinci_cli.rl.config import RunConfig, flag_layer
from vinci_cli.rl.sweep import SweepSpec, plan
from vinci_cli.rl.sweep_run import run_sweep
from vinci_cli.rl.trainer import load_agent, read_metrics

EPISODES = {"pixels": 20, "black-pixels": 100}
"""The paper's episode budgets (``--episodes`` overrides them)."""


def sweep_spec(reward: str, episodes: int, seeds: list[int], threads: int,
               model: str | None) -> SweepSpec:
    """``vinci sweep --reward R --episodes N --seeds S... --cpus-per-trial T`` with ``[train]
    device = "cpu"``: each trial is the run ``vinci train --reward R --episodes N --seed S
    --threads T --device cpu [--model M]`` trains (defaults < the preset < these flags)."""
    layer = flag_layer({"env": {"reward": reward, "model": model},
                        "train": {"episodes": episodes, "device": "cpu"}})
    return SweepSpec((layer,), tuple(seeds), cpus_per_trial=threads)


def render_env(config: RunConfig) -> Any:
    """The run's environment as training built it (``trainer.make_env``), rendering its
    canvas (``render_mode`` is an argument of the env, not an ``[env]`` field)."""
    import gymnasium

    return gymnasium.make(ENV_ID, disable_env_checker=True, config=config.env,
                          render_mode="rgb_array", max_episode_steps=config.env.max_strokes)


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
        # every seed of a reward is one trial of a sweep on local Ray (docs/sweep.md):
        # --cpus-per-trial = --threads, so the trials are the runs vinci train would train
        spec = sweep_spec(reward, budget, args.seeds, args.threads, args.model)
        sweep_dir = args.runs / reward
        if not args.reuse:
            t0 = time.perf_counter()
            done = run_sweep(spec, sweep_dir, resume=(sweep_dir / "sweep.json").is_file())
            print(f"{reward}: sweep of {len(args.seeds)} seeds in "
                  f"{time.perf_counter() - t0:.1f} s", flush=True)
            if done.interrupted:
                raise SystemExit(f"{reward}: interrupted; run again to finish the sweep")
        for trial in plan(spec):
            seed, run_dir = trial.seed, sweep_dir / "trials" / trial.name
            summary = json.loads((run_dir / "summary.json").read_text())
            curve = [float(r["final_reward"]) for r in read_metrics(run_dir / "metrics.csv")]
            final, first = summary["final_reward"], summary["episodes_to_threshold"]
            best_eval, last_eval = summary["eval_reward"], summary.get("final_eval_reward")
            best_episode, wall = summary.get("best_eval_episode"), summary["wall_s"]
            curves[seed] = curve
            agent = load_agent(run_dir)  # the best greedy evaluation's actor
            env = render_env(agent.config)
            fresh = agent.episode(env, seed=0)  # the greedy episode again, in this process
            strokes = fresh.strokes
            canvases.append(env.render()[:, :, 0])  # what the reward saw: the env's own ink
            env.close()
            sketches.append(strokes)
            row = {"reward": reward, "seed": seed, "episodes": budget,
                   "final_reward": final, "episodes_to_0.9": first,
                   "eval_reward": best_eval, "best_eval_episode": best_episode,
                   "final_eval_reward": last_eval, "fresh_eval": fresh.final_reward,
                   "checkpoint": agent.checkpoint, "wall_s": round(wall, 1),
                   "sketch": describe(strokes), "run_dir": str(run_dir)}
            results.append(row)
            print(json.dumps(row), flush=True)
        args.out.mkdir(parents=True, exist_ok=True)
        plot_curves(args.out / f"paper-{reward}-curves.png", reward, curves, budget)
        from vinci_cli.sketch.render import write_sketches

        write_sketches(args.out / f"paper-{reward}-sketches.png", sketches)
        fileio.write_bytes(args.out / f"paper-{reward}-canvas.png", canvas_grid(canvases))
        mine = [r for r in results if r["reward"] == reward]
        ok = [r for r in mine if _at_least(r["final_reward"]) and _at_least(r["eval_reward"])]
        ok_last = [r for r in mine
                   if _at_least(r["final_reward"]) and _at_least(r["final_eval_reward"])]
        print(f"{reward}: {len(ok)}/{len(args.seeds)} seeds reach final ≥ 0.9 and best greedy "
              f"eval ≥ 0.9 within {budget} episodes ({len(ok_last)}/{len(args.seeds)} with the "
              "last greedy eval)", flush=True)
    if args.json:
        fileio.write_json(args.json, results)
    print("| reward | seed | final reward | episodes to 0.9 | greedy eval best (episode) | "
          "greedy eval last | sketch | wall s |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in results:
        sk = r["sketch"]
        print(f"| {r['reward']} | {r['seed']} | {_num(r['final_reward'])} | "
              f"{r['episodes_to_0.9'] or '—'} | {_num(r['eval_reward'])} "
              f"({r['best_eval_episode'] or '—'}) | {_num(r['final_eval_reward'])} | "
              f"{sk['shape']} {sk.get('width', 0)}×{sk.get('height', 0)} px, "
              f"{sk['ink_pixels']} ink | {r['wall_s']} |")


def _at_least(x: float | None, bar: float = 0.9) -> bool:
    return x is not None and x >= bar


def _num(x: float | None) -> str:
    return "—" if x is None else f"{x:+.3f}"


if __name__ == "__main__":
    main()
