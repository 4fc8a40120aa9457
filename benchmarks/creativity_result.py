"""The result to show: a DDPG agent trained on the `creative` reward against plain Sketch-RNN
sampling at temperatures 0.25 / 0.5 / 1.0, all on the Torrance battery.

1. Train the DDPG agent with R2's trainer (``vinci train``), the actor initialised from a
   pretrained class model (``actor_init``), on ``creative`` with a class bank and a reference
   model.
2. Run the battery (``vinci torrance``) on the agent and on the same class model sampled at
   the three temperatures, scored with the full bank.
3. Print and write the side-by-side table (``RESULT_DIR/result.md``) and a grid picture of
   each subject's responses to the construction and circles items.

    nice -n 5 python benchmarks/creativity_result.py --out runs/creativity-result \
        --also ../shared/models/sketch-rnn-js/sheep.gen.json@0.5

Everything is seeded: the same command repeats on a CPU.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "models" / "sketch-rnn-js"
TRAIN_BANK = ("sheep", "bird", "rabbit", "dog", "bear", "monkey", "parrot", "dolphin",
              "lobster", "rhinoceros")

ROWS = (
    ("fluency", "fluency (valid)", "{:d}"),
    ("validity", "validity", "{:.0%}"),
    ("flexibility", "flexibility (distinct classes)", "{:d}"),
    ("flexibility_per_item", "flexibility per item", "{:.2f}"),
    ("sds", "SDS (nats)", "{:.3f}"),
    ("originality", "originality (points)", "{:.0f}"),
    ("originality_per_valid", "originality per valid", "{:.3f}"),
    ("surprise", "surprise (NLL/step)", "{:.3f}"),
    ("elaboration_strokes", "elaboration (strokes)", "{:.2f}"),
    ("closure", "closure (0–2)", "{:.2f}"),
    ("added_strokes", "added pen-down strokes (mean)", "{:.2f}"),
    ("straight_line_share", "single straight line (share)", "{:.0%}"),
    ("composite", "composite (mean z)", "{:+.3f}"),
)


def _fmt(v, fmt: str) -> str:
    if v is None:
        return "–"
    return fmt.format(int(v)) if fmt.endswith("d}") else fmt.format(float(v))


def table(doc: dict) -> str:
    subs = doc["subjects"]
    lines = ["| measure | " + " | ".join(s["name"] for s in subs) + " |",
             "|---|" + "---:|" * len(subs)]
    for key, label, fmt in ROWS:
        lines.append(f"| {label} | " + " | ".join(_fmt(s.get(key), fmt) for s in subs) + " |")
    return "\n".join(lines)


def grids(doc: dict, out: Path, items: tuple[str, ...]) -> list[Path]:
    import numpy as np

    from vinci_cli.sketch.formats import SketchRecord
    from vinci_cli.sketch.render import write_sketches

    written = []
    for s in doc["subjects"]:
        rows = [r for r in doc["responses"] if r["subject"] == s["name"] and r["item"] in items]
        if not rows:
            continue
        recs = [SketchRecord(np.asarray(r["strokes"], np.float32), r["n_seed"]) for r in rows]
        caps = [f"{r['label']}{'' if r['valid'] else ' (invalid)'}" for r in rows]
        safe = "".join(c if c.isalnum() else "_" for c in s["name"])
        path = out / f"grid-{safe}.png"
        # one row per item drawn (an --item selection may hold only one of ``items``)
        columns = max(1, len(rows) // len({r["item"] for r in rows}))
        write_sketches(path, recs, size=160, captions=caps, columns=columns)
        written.append(path)
    return written


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/creativity-result")
    ap.add_argument("--model", default="default",
                    help="the drawer: actor init (a conditional VAE) and the sampled baseline")
    ap.add_argument("--reference", default="default",
                    help="the generic reference model of the novelty and surprise terms")
    ap.add_argument("--bank", default=str(SHARED), help="class bank of the Torrance scoring")
    ap.add_argument("--train-bank", default=",".join(
        str(SHARED / f"{c}.gen.json") for c in TRAIN_BANK if (SHARED / f"{c}.gen.json").exists()
    ), help="class bank of the reward (smaller: it is called every step)")
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--max-strokes", type=int, default=60)
    ap.add_argument("--responses", type=int, default=4)
    ap.add_argument("--max-len", type=int, default=60, help="new rows per sampled response")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--item", action="append", help="only these battery items")
    ap.add_argument("--also", action="append", default=[],
                    help="extra model subjects NAME@T (e.g. a class model for reference)")
    ap.add_argument("--originality-pool", default="run",
                    help="class shares per 'item' or over the 'run' (the default here: a few "
                    "responses per item make every class >= 5 %% of its item)")
    ap.add_argument("--max-nll", type=float, default=None,
                    help="also require the best class NLL/step <= this to be recognised")
    ap.add_argument("--reward-max-nll", type=float, default=None,
                    help="max_nll of the reward's bank (recognition also needs a fit)")
    ap.add_argument("--tag", default="", help="suffix of the report dir and result file")
    ap.add_argument("--skip-train", action="store_true", help="reuse OUT/agent")
    ap.add_argument("--train-seed-shape", action="append", default=[],
                    help="start training episodes from this seed shape (repeatable, round "
                    "robin; default: a blank page)")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(args.threads)
    from vinci_cli.creativity import bank as classify
    from vinci_cli.creativity import measures, subjects
    from vinci_cli.creativity import run as battery_run
    from vinci_cli.creativity.items import select_items
    from vinci_cli.model import store
    from vinci_cli.rl import config as rl_config
    from vinci_cli.rl import trainer

    out = Path(args.out)
    run_dir = out / "agent"
    t0 = time.perf_counter()
    if not args.skip_train:
        cfg = store.load_model(args.model).config
        if cfg.conditional:
            # The paper's set-up: the env observes the model's encoder latent and the actor
            # starts as the model's decoder (sizes must match the model).
            env_extra = {"model": args.model}
            ddpg_extra = {"dec_rnn_size": cfg.dec_rnn_size, "num_mixture": cfg.num_mixture}
            actor_init = args.model
        else:
            print("note: the model is decoder-only; the trainer's actor_init needs a "
                  "conditional VAE, so the actor starts untrained and observes only the "
                  "previous stroke (encoder none)", flush=True)
            env_extra, ddpg_extra, actor_init = {"encoder": "none"}, {}, None
        # as vinci train resolves its flags: defaults < the reward's preset < these
        config = rl_config.resolve([rl_config.flag_layer({
            "env": {"reward": "creative",
                    "reward_options": {"bank": args.train_bank, "reference": args.reference,
                                       **({} if args.reward_max_nll is None
                                          else {"max_nll": args.reward_max_nll})},
                    "max_strokes": args.max_strokes, **env_extra},
            "ddpg": ddpg_extra,
            "train": {"episodes": args.episodes, "seed": args.seed, "threads": args.threads,
                      "checkpoint_every": 5, "seed_shapes": tuple(args.train_seed_shape),
                      "actor_init": actor_init},
        })])
        for note in config.notes():
            print(f"note: {note}", flush=True)
        print(f"training: {config.to_dict()}", flush=True)

        def show(st) -> None:
            print(f"episode {st.episode}/{st.total_episodes}: final {st.final_reward:+.3f} "
                  f"mean {st.mean_reward:+.3f} ({st.wall_s:.1f} s)", flush=True)

        summary = trainer.train(config, run_dir, progress_callback=show)
        print(f"trained in {time.perf_counter() - t0:.0f} s: {summary.to_json()}", flush=True)
    t_train = time.perf_counter() - t0

    people = [subjects.agent_subject(str(run_dir))] + [
        subjects.parse_model_subject(f"{args.model}@{t}") for t in (0.25, 0.5, 1.0)
    ] + [subjects.parse_model_subject(a) for a in args.also]
    run = battery_run.BatteryConfig(responses=args.responses, seed=args.seed, max_len=args.max_len)
    responders = [subjects.Responder(s, run.max_len) for s in people]
    bank = classify.ClassBank.load(
        args.bank, classify.BankConfig(**({} if args.max_nll is None else
                                          {"max_nll": args.max_nll}))
    )
    ref = (args.reference, store.load_model(args.reference))
    items = select_items(args.item, run.form)
    t1 = time.perf_counter()
    scoring = measures.ScoringConfig(originality_pool=args.originality_pool)
    doc = battery_run.run_battery(responders, items, bank, ref, str(out / f"report{args.tag}"),
                                  run, scoring, on_step=lambda d: print(d, flush=True))
    t_test = time.perf_counter() - t1
    md = table(doc)
    pics = grids(doc, out / f"report{args.tag}", ("construction", "repeated-circles"))
    summary = json.loads((run_dir / "summary.json").read_text())
    text = (
        f"{md}\n\nagent: {summary}\ntrain {t_train:.0f} s, battery {t_test:.0f} s; "
        f"{len(items)} items x {args.responses} responses; bank {len(bank)} classes\n"
        + "".join(f"picture: {p}\n" for p in pics)
    )
    (out / f"result{args.tag}.md").write_text(text, encoding="utf-8")
    print(text)


if __name__ == "__main__":
    main()
