"""How often each teacher runs out of rows, and how the recogniser judges its cut-off and its
finished drawings (docs/pretrain.md, "Lantern: the teacher's unfinished drawings").

Usage::

    python benchmarks/teacher_cutoff.py [--teachers ../shared/models/sketch-rnn-js] \\
        [--temperature 0.5] [--sample-seeds 41 42 ...] [--classes lantern ...] [--threads 2]

A teacher's sample is *cut off* when it reaches the teacher's ``max_seq_len`` rows without an
end token (sketch-rnn-js stops drawing there). ``vinci pretrain-data`` draws such samples
again unless ``--keep-unfinished``, so a student of its data never sees them. Per class:
the share of the teacher's samples that are cut off, and the share of each kind that the
embedded recogniser calls the class. The samples are those of ``drawer_recognised.py``'s
teacher column for the same sample seeds (32 a class a seed).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from vinci_cli.creativity.recogniser import load_recogniser
from vinci_cli.model.distill import class_name, teacher_files
from vinci_cli.model.sampling import sample
from vinci_cli.model.sketch_rnn_js import read_gen_json
from vinci_cli.seeding import derive_seed, torch_generator


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--teachers", type=Path, default=Path("../shared/models/sketch-rnn-js"))
    ap.add_argument("--temperature", type=float, default=0.5)
    ap.add_argument("--sample-seeds", type=int, nargs="+", default=list(range(41, 53)))
    ap.add_argument("--samples", type=int, default=32)
    ap.add_argument("--classes", nargs="+", default=None, metavar="NAME")
    ap.add_argument("--recogniser", type=Path, default=None)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    recogniser = load_recogniser(args.recogniser)
    files = teacher_files(args.teachers)
    print("| class | rows | cut off | recognised, finished | recognised, cut off |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for k, path in enumerate(files):  # k: the class index drawer_recognised.py seeds with
        name = class_name(path)
        if args.classes is not None and name not in args.classes:
            continue
        teacher = read_gen_json(path)
        limit = teacher.config.max_seq_len
        hits = {True: 0, False: 0}
        seen = {True: 0, False: 0}
        for seed in args.sample_seeds:
            drawn = sample(teacher, args.samples, temperature=args.temperature,
                           generator=torch_generator(derive_seed(seed, 2, k)))
            for sketch, verdict in zip(drawn, recogniser.classify(drawn), strict=True):
                cut = len(sketch) >= limit
                seen[cut] += 1
                hits[cut] += verdict.recognized and verdict.label == name
        n = seen[True] + seen[False]
        print(f"| {name} | {limit} | {seen[True] / n:.0%} | {_share(hits[False], seen[False])} "
              f"| {_share(hits[True], seen[True])} |", flush=True)


def _share(hit: int, seen: int) -> str:
    return f"{hit / seen:.0%} ({hit}/{seen})" if seen else "—"


if __name__ == "__main__":
    main()
