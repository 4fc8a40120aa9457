"""The creativity experiment with a generate-and-test agent (docs/creativity.md): for each
response the agent draws K candidates from a drawer at τ 0.5 and keeps those the
``creative`` reward scores best, a class it has not drawn yet for the item preferred
(subject ``bestK:DRAWER@0.5``, ``vinci_cli/creativity/subjects.py``). Against the starting
drawer at τ 0.25 / 0.5 / 1.0 and any ``--also`` subject on the whole battery (Form B), per
seed, and their mean: the same subjects, seeds and battery as ``creativity_finetune.py``,
so the τ baselines draw the very same responses.

    nice python benchmarks/creativity_search.py --out runs/creative-search --seeds 0 1 2 \\
        --candidates 8 [--drawer default | --drawer 'runs/creative-ft/seed-{seed}/drawer'] \\
        --also ../shared/models/sketch-rnn-js/sheep.gen.json@0.5

``--drawer`` may name a fine-tuned drawer per seed (``{seed}`` is replaced); with
``--candidates 1`` the agent is that drawer sampled plainly (``creativity_finetune.py``'s
battery again). ``--judge-recogniser DIR`` scores the battery with another recogniser than
the one the search (and the fine-tuning) optimised: a held-out judge.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from creativity_result import against_the_drawer, table, write_summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/creative-search")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--candidates", type=int, default=8)
    ap.add_argument("--drawer", default="default",
                    help="the agent's drawer ({seed} is replaced by the seed)")
    ap.add_argument("--responses", type=int, default=4)
    ap.add_argument("--max-len", type=int, default=40)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--also", action="append", default=[])
    ap.add_argument("--judge-recogniser", type=Path, default=None,
                    help="the battery's judge (default: the embedded recogniser)")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(args.threads)
    from vinci_cli.creativity import subjects
    from vinci_cli.creativity.judge import RecogniserJudge
    from vinci_cli.creativity.recogniser import load_recogniser

    out = Path(args.out)
    judge = RecogniserJudge(load_recogniser(args.judge_recogniser))
    per_seed, text = [], []
    for seed in args.seeds:
        drawer = args.drawer.format(seed=seed)
        agent = (f"best{args.candidates}:{drawer}@0.5" if args.candidates > 1
                 else f"{drawer}@0.5")
        _, pics, rows, took = against_the_drawer(
            subjects.parse_model_subject(agent), args.also, seed, args.responses,
            args.max_len, judge, out / f"seed-{seed}" / "report")
        rows[0]["name"] = f"best of {args.candidates}" if args.candidates > 1 else "agent"
        per_seed.append(rows)
        block = (f"## seed {seed}\n\nagent: {agent}\n\n{table(rows)}\n\nbattery {took:.0f} s "
                 "(every subject)\n" + "".join(f"picture: {p}\n" for p in pics))
        print(block, flush=True)
        text.append(block)
    write_summary(out, args.seeds, per_seed, text)


if __name__ == "__main__":
    main()
