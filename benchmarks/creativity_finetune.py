"""The creativity experiment with the drawer itself as the policy (docs/creativity.md):
REINFORCE with a KL anchor (``vinci_cli/rl/finetune.py``) on ``creative``, then the whole
battery: the fine-tuned drawer at τ 0.5 against the starting drawer at τ 0.25 / 0.5 / 1.0,
per training seed, and their mean.

    nice python benchmarks/creativity_finetune.py --out runs/creative-ft --seeds 0 1 2 \
        [--eval-every N]     # keep the update that scores best on Form A's starts
        [--diversity-weight W]  # pay for classes the policy rarely draws
        [--temperature T]       # train the drawer's density at the τ it is used at
        [--candidates K]        # learn each start's best of K drawings (expert iteration)
        [--learn ideas]         # learn which class to draw from each start, drawer frozen
        [--guided]              # every drawer draws at its own class-guidance weights
        [--reuse RUN_DIR]       # no training: the battery on RUN_DIR's seed models
        [--judge RECOGNISER]    # the battery judged by another recogniser

Training starts from a blank page and Form B's figures; the battery is Form B; the
optional early stopping evaluates on Form A (a held-out form), never on Form B.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from creativity_result import against_the_drawer, table, write_summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/creative-ft")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr", type=float, default=3e-5)
    ap.add_argument("--kl-weight", type=float, default=0.1)
    ap.add_argument("--eval-every", type=int, default=0,
                    help="evaluate on Form A's starts every N updates, keep the best")
    ap.add_argument("--diversity-weight", type=float, default=0.0,
                    help="w of the class-rarity bonus (vinci finetune --diversity-weight)")
    ap.add_argument("--temperature", type=float, default=1.0,
                    help="τ the training drawings are sampled at (vinci finetune --temperature)")
    ap.add_argument("--candidates", type=int, default=1,
                    help="K > 1: learn each start's best of K (vinci finetune --candidates)")
    ap.add_argument("--diversity-per-start", action="store_true",
                    help="count classes per start (vinci finetune --diversity-per-start)")
    ap.add_argument("--learn", choices=("drawer", "ideas"), default="drawer",
                    help="what learns (vinci finetune --learn): the drawer's weights or its "
                    "idea policy")
    ap.add_argument("--ideas-lr", type=float, default=0.05,
                    help="Adam's rate on the idea policy (vinci finetune --ideas-learning-rate)")
    ap.add_argument("--fit-sharpness", type=float, default=1.0,
                    help="k of the idea policy's fit prior softmax(k f) (vinci finetune "
                    "--fit-sharpness)")
    ap.add_argument("--guided", action="store_true",
                    help="draw every class at the drawer's own guidance weight, in training "
                    "(vinci finetune --guided) and for every drawer in the battery")
    ap.add_argument("--reuse", type=Path, default=None, metavar="RUN_DIR",
                    help="no training: load RUN_DIR/seed-S/drawer (an earlier run's) and run "
                    "the battery only, into --out")
    ap.add_argument("--judge", type=Path, default=None, metavar="RECOGNISER_DIR",
                    help="judge the battery by this recogniser instead of the embedded one "
                    "(the training's reward keeps the embedded one): a judge the agent never "
                    "saw")
    ap.add_argument("--reward-opt", action="append", default=[], metavar="KEY=VALUE",
                    help="an option of the creative reward (vinci finetune --reward-opt), e.g. "
                    "recogniser=DIR to train against another judge")
    ap.add_argument("--responses", type=int, default=4)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--also", action="append", default=[])
    args = ap.parse_args()

    import torch

    torch.set_num_threads(args.threads)
    from vinci_cli.cli.train import parse_options
    from vinci_cli.creativity import subjects
    from vinci_cli.creativity.items import battery_starts
    from vinci_cli.creativity.judge import RecogniserJudge
    from vinci_cli.creativity.recogniser import load_recogniser
    from vinci_cli.model import store
    from vinci_cli.rl.finetune import FinetuneConfig, finetune
    from vinci_cli.rl.ideas import learn_ideas

    out = Path(args.out)
    judge = RecogniserJudge(load_recogniser(args.judge))
    starts = battery_starts()
    per_seed, text = [], []
    for seed in args.seeds:
        cfg = FinetuneConfig(reward_options=parse_options(args.reward_opt), steps=args.steps,
                             batch=args.batch, learning_rate=args.lr,
                             kl_weight=args.kl_weight, seed_shapes=starts, seed=seed,
                             eval_every=args.eval_every,
                             diversity_weight=args.diversity_weight,
                             temperature=args.temperature, candidates=args.candidates,
                             learn=args.learn, ideas_learning_rate=args.ideas_lr,
                             diversity_per_start=args.diversity_per_start,
                             fit_sharpness=args.fit_sharpness, guided=args.guided,
                             eval_shapes=battery_starts("A") if args.eval_every else ())
        t0 = time.perf_counter()

        def show(step: int, st: dict, seed: int = seed, t0: float = t0) -> None:
            if step % 10 == 0 or step == 1 or "eval" in st:
                held = f" held-out {st['eval']:+.4f}" if "eval" in st else ""
                kept = (f" kept {st['kept']:.0f} at {st['kept_reward']:+.3f}"
                        if "kept" in st else "")
                kept += f" entropy {st['entropy']:.2f}" if "entropy" in st else ""
                print(f"seed {seed} step {step}: reward {st['reward']:+.3f} recognised "
                      f"{st['recognised']:.0%} classes {st['classes']:.0f} rarity "
                      f"{st['rarity']:+.2f} kl {st['kl']:+.2f}{held}{kept} "
                      f"({time.perf_counter() - t0:.0f} s)", flush=True)

        model_dir = out / f"seed-{seed}" / "drawer"
        if args.reuse is not None:
            model_dir = args.reuse / f"seed-{seed}" / "drawer"
            tuned = store.load_model(str(model_dir))
        else:
            run = learn_ideas if args.learn == "ideas" else finetune
            tuned = run(store.load_model("default"), cfg, show)
            tuned.save(model_dir)
        t_train = time.perf_counter() - t0
        _, pics, rows, t_battery = against_the_drawer(
            subjects.parse_model_subject(f"{model_dir}@0.5")._replace(
                guidance=None if args.guided else 0.0), args.also, seed,
            args.responses, cfg.max_len, judge, out / f"seed-{seed}" / "report",
            guidance=None if args.guided else 0.0)
        rows[0]["name"] = "fine-tuned τ 0.5"
        per_seed.append(rows)
        kept = tuned.metadata.get("finetune_selected")
        kept_s = f", kept update {kept['step']}" if kept else ""
        trained = (f"the model of {model_dir} reused" if args.reuse is not None else
                   f"fine-tuning {t_train:.0f} s ({cfg.steps} updates x {cfg.batch} starts x "
                   f"{cfg.candidates} drawings{kept_s})")
        block = (f"## seed {seed}\n\n{table(rows)}\n\n{trained}, battery "
                 f"{t_battery:.0f} s\n" + "".join(f"picture: {p}\n" for p in pics))
        print(block, flush=True)
        text.append(block)
    write_summary(out, args.seeds, per_seed, text)


if __name__ == "__main__":
    main()
