"""The creativity experiment (docs/creativity.md): a DDPG agent fine-tuned from the drawer on
``creative``, anchored to the drawer, against the same drawer sampled at τ 0.25 / 0.5 / 1.0,
on the whole Torrance battery, for several training seeds.

Per seed: (1) train the agent with ``vinci train``'s engine from ``--config`` (default
``configs/creative.toml``) at that seed; (2) run the battery (every item of Form B,
``--responses`` each) on the agent, the drawer at the three temperatures and any ``--also``
subjects (a teacher model for reference), judged by the embedded recogniser; (3) write the
seed's table. Then the mean over seeds. Pictures: every subject's responses on every item
(``OUT/seed-S/report/grid-*.png``). Everything is seeded: the same command repeats on a CPU.

    nice python benchmarks/creativity_result.py --out runs/creative-result --seeds 0 1 2 \\
        --also ../shared/models/sketch-rnn-js/sheep.gen.json@0.5
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

ROWS = (
    ("fluency", "fluency (valid)", "{:.1f}"),
    ("validity", "validity", "{:.0%}"),
    ("flexibility", "flexibility (distinct classes)", "{:.1f}"),
    ("flexibility_per_item", "flexibility per item", "{:.2f}"),
    ("originality", "originality (points)", "{:.1f}"),
    ("surprise", "surprise (NLL/step)", "{:.3f}"),
    ("elaboration_strokes", "elaboration (strokes)", "{:.2f}"),
    ("closure", "closure (0–2)", "{:.2f}"),
    ("added_strokes", "added pen-down strokes", "{:.2f}"),
    ("straight_line_share", "single straight lines", "{:.0%}"),
    ("composite", "composite (mean z)", "{:+.3f}"),
)


def _fmt(v, fmt: str) -> str:
    return "–" if v is None else fmt.format(float(v))


def table(subjects: list[dict]) -> str:
    lines = ["| measure | " + " | ".join(s["name"] for s in subjects) + " |",
             "|---|" + "---:|" * len(subjects)]
    for key, label, fmt in ROWS:
        lines.append(f"| {label} | " + " | ".join(_fmt(s.get(key), fmt) for s in subjects)
                     + " |")
    return "\n".join(lines)


def mean_subjects(docs: list[list[dict]]) -> list[dict]:
    """The per-seed subject rows averaged key by key (None where a seed has no value)."""
    out = []
    for rows in zip(*docs, strict=True):
        merged = {"name": rows[0]["name"]}
        for key, _, _ in ROWS:
            vals = [r.get(key) for r in rows if r.get(key) is not None]
            merged[key] = float(np.mean(vals)) if vals else None
        out.append(merged)
    return out


def grids(doc: dict, out: Path) -> list[Path]:
    """One picture per subject: its responses, one row per item."""
    from vinci_cli.sketch.formats import SketchRecord
    from vinci_cli.sketch.render import write_sketches

    written = []
    for s in doc["subjects"]:
        rows = [r for r in doc["responses"] if r["subject"] == s["name"]]
        if not rows:
            continue
        recs = [SketchRecord(np.asarray(r["strokes"], np.float32), r["n_seed"]) for r in rows]
        caps = [f"{r['label']}{'' if r['valid'] else ' (invalid)'}" for r in rows]
        safe = "".join(c if c.isalnum() else "_" for c in s["name"])
        path = out / f"grid-{safe}.png"
        columns = max(1, len(rows) // len({r["item"] for r in rows}))
        write_sketches(path, recs, size=120, captions=caps, columns=columns)
        written.append(path)
    return written


def against_the_drawer(agent, also: list[str], seed: int, responses: int, max_len: int,
                       judge, report: Path, guidance: float | None = 0.0
                       ) -> tuple[dict, list[Path], list[dict], float]:
    """The whole battery (Form B) on ``agent`` (a Subject) beside the default drawer at τ
    0.25 / 0.5 / 1.0 and the ``also`` subjects, judged by ``judge``, surprise under the
    default drawer, originality pooled over the run: the scores document, the grids, the
    subject rows and the seconds it took. ``guidance``: the τ baselines' class guidance
    (``None``: the drawer's own weight per class, ``default@T w=own``; 0: plain, the
    figures before it); a guided run also keeps the plain τ baselines, after the guided
    ones, so the agent is scored against both in one population. The subjects' order is
    fixed, so for one seed the τ baselines draw the same responses whichever agent stands
    first."""
    from vinci_cli.creativity import run as battery_run
    from vinci_cli.creativity import subjects
    from vinci_cli.creativity.items import battery
    from vinci_cli.creativity.measures import ScoringConfig
    from vinci_cli.model import store

    temperatures = (0.25, 0.5, 1.0)
    plain = [subjects.parse_model_subject(f"default@{t}") for t in temperatures]
    guided = [] if guidance == 0 else [
        s._replace(name=f"{s.name} w={'own' if guidance is None else f'{guidance:g}'}",
                   guidance=guidance) for s in plain]
    people = [agent] + guided + plain + [
        subjects.parse_model_subject(a) for a in also]
    run = battery_run.BatteryConfig(responses=responses, seed=seed, max_len=max_len)
    t0 = time.perf_counter()
    doc = battery_run.run_battery(people, battery("B"), judge,
                                  ("default", store.load_model("default")), str(report),
                                  run, ScoringConfig(originality_pool="run"))
    took = time.perf_counter() - t0
    return doc, grids(doc, report), subject_rows(doc), took


def write_summary(out: Path, seeds: list[int], per_seed: list[list[dict]],
                  text: list[str]) -> None:
    """Print the mean over seeds and write ``OUT/result.md`` (every seed's block and the
    mean) and ``OUT/result.json``."""
    mean = mean_subjects(per_seed)
    text.append(f"## mean over seeds {seeds}\n\n{table(mean)}\n")
    print(text[-1])
    out.mkdir(parents=True, exist_ok=True)
    (out / "result.md").write_text("\n".join(text), encoding="utf-8")
    (out / "result.json").write_text(json.dumps({"seeds": seeds, "per_seed": per_seed,
                                                 "mean": mean}, indent=1), encoding="utf-8")


def subject_rows(doc: dict) -> list[dict]:
    rows = []
    for s in doc["subjects"]:
        name = "agent" if s["name"].startswith("agent:") else s["name"]
        rows.append({"name": name, **{k: s.get(k) for k, _, _ in ROWS}})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/creative-result")
    ap.add_argument("--config", default=str(ROOT / "configs" / "creative.toml"))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--episodes", type=int, default=None, help="override the config's")
    ap.add_argument("--threads", type=int, default=None, help="override the config's")
    ap.add_argument("--responses", type=int, default=4)
    ap.add_argument("--drawer", default="default", help="the sampled baseline")
    ap.add_argument("--item", action="append", help="only these battery items")
    ap.add_argument("--also", action="append", default=[],
                    help="extra model subjects NAME@T (e.g. a teacher for reference)")
    ap.add_argument("--skip-train", action="store_true", help="reuse OUT/seed-S/agent")
    ap.add_argument("--originality-pool", default="run",
                    help="class shares per 'item' or over the 'run' (the default here: with "
                    "a few responses per item every class is >= 5 %% of its item, so every "
                    "subject scores 0 per item)")
    args = ap.parse_args()

    import torch

    from vinci_cli.creativity import run as battery_run
    from vinci_cli.creativity import subjects
    from vinci_cli.creativity.items import select_items
    from vinci_cli.creativity.judge import RecogniserJudge
    from vinci_cli.creativity.measures import ScoringConfig
    from vinci_cli.creativity.recogniser import load_recogniser
    from vinci_cli.model import store
    from vinci_cli.rl import config as rl_config
    from vinci_cli.rl import trainer

    out = Path(args.out)
    judge = RecogniserJudge(load_recogniser())
    per_seed: list[list[dict]] = []
    text = []
    for seed in args.seeds:
        run_dir = out / f"seed-{seed}" / "agent"
        notes: list[str] = []
        layers = [rl_config.file_layer(Path(args.config), notes),
                  rl_config.flag_layer({"train": {"seed": seed, "episodes": args.episodes,
                                                  "threads": args.threads}})]
        config = rl_config.resolve(layers)
        torch.set_num_threads(config.train.threads or torch.get_num_threads())
        t0 = time.perf_counter()
        if not args.skip_train:
            def show(st, seed: int = seed) -> None:
                if st.episode % 10 == 0:
                    print(f"seed {seed} episode {st.episode}/{st.total_episodes}: final "
                          f"{st.final_reward:+.3f} ({st.wall_s:.1f} s)", flush=True)

            summary = trainer.train(config, run_dir, progress_callback=show)
            print(f"seed {seed}: trained in {summary.wall_s:.0f} s", flush=True)
        t_train = time.perf_counter() - t0
        max_len = config.env.max_strokes  # the sampled drawer gets the agent's row budget
        people = [subjects.agent_subject(str(run_dir))] + [
            subjects.parse_model_subject(f"{args.drawer}@{t}") for t in (0.25, 0.5, 1.0)
        ] + [subjects.parse_model_subject(a) for a in args.also]
        run = battery_run.BatteryConfig(responses=args.responses, seed=seed, max_len=max_len)
        items = select_items(args.item, run.form)
        ref = ("default", store.load_model("default"))
        t1 = time.perf_counter()
        report = out / f"seed-{seed}" / "report"
        doc = battery_run.run_battery(people, items, judge, ref, str(report), run,
                                      ScoringConfig(originality_pool=args.originality_pool))
        t_test = time.perf_counter() - t1
        pics = grids(doc, report)
        rows = subject_rows(doc)
        per_seed.append(rows)
        summary = json.loads((run_dir / "summary.json").read_text())
        classes = {}
        for r in doc["responses"]:
            if r["valid"]:
                name = "agent" if r["subject"].startswith("agent:") else r["subject"]
                classes.setdefault(name, {}).setdefault(r["label"], 0)
                classes[name][r["label"]] += 1
        block = (f"## seed {seed}\n\n{table(rows)}\n\nvalid classes: "
                 + "; ".join(f"{k}: " + ", ".join(f"{c} {n}" for c, n in sorted(
                     v.items(), key=lambda x: -x[1])) for k, v in classes.items())
                 + f"\n\ntrain {summary['wall_s']:.0f} s ({summary['episodes']} episodes, "
                 f"this call {t_train:.0f} s), battery {t_test:.0f} s; {len(items)} items × "
                 f"{args.responses} responses\n" + "".join(f"picture: {p}\n" for p in pics))
        print(block, flush=True)
        text.append(block)
    write_summary(out, args.seeds, per_seed, text)


if __name__ == "__main__":
    main()
