"""Rendering and data I/O speed, side by side in one run.

    python benchmarks/bench_render.py [--repeat 5]

Renders the same sketches with each renderer (PNG supersampled vs hard-edged, SVG, GIF, a
grid) and times the readers, then prints milliseconds per call and ratios to the hard-edged
PNG. Uses the aaron_sheep test split from ../shared when present, else Vinci's seed shapes.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from PIL import Image

from vinci_cli.sketch import formats as data
from vinci_cli.sketch import render
from vinci_cli.sketch.shapes import seed_shape, seed_shape_names

SHARED = Path(os.environ.get("VINCI_SHARED", Path(__file__).resolve().parents[2] / "shared"))
SHEEP = SHARED / "data" / "sketch-rnn" / "aaron_sheep.npz"


def _time(fn: Callable[[], object], repeat: int) -> float:
    """Median wall time of ``fn`` in milliseconds (one warm-up call first)."""
    fn()
    runs = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        runs.append((time.perf_counter() - t) * 1000)
    return statistics.median(runs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    if SHEEP.is_file():
        sketches = data.load_npz(SHEEP)["test"][:16]
        source = f"{SHEEP.name} test[:16]"
    else:
        sketches = [seed_shape(n) for n in seed_shape_names()[:16]]
        source = "16 seed shapes"
    one = data.SketchRecord(sketches[0], n_seed=min(10, len(sketches[0])))
    recs = [data.SketchRecord(s) for s in sketches]
    rows = sum(len(s) for s in sketches)
    print(f"sketches: {source} ({rows} rows, first sketch {len(sketches[0])} rows)")

    aa = render.RenderStyle()
    hard = render.RenderStyle(antialias=False)
    tmp = Path(tempfile.mkdtemp())
    cases: list[tuple[str, Callable[[], object]]] = [
        ("png 256 hard-edged (1 sketch)", lambda: render.render_png(one, hard)),
        ("png 256 4x supersampled (1 sketch)", lambda: render.render_png(one, aa)),
        ("svg (1 sketch)", lambda: render.render_svg(one, aa)),
        ("gif per stroke (1 sketch)", lambda: render.render_gif([one], aa)),
        ("png grid 4x4 supersampled", lambda: render.render_grid(recs, aa)),
        ("svg grid 4x4", lambda: render.render_svg_grid(recs, aa)),
        ("write sketch JSON (16 sketches)",
         lambda: data.write_sketches_json(tmp / "s.json", recs)),
        ("read sketch JSON (16 sketches)", lambda: data.read_sketches(tmp / "s.json")),
    ]
    # The supersampled grid's downsampling step alone, two ways, on the same 4x image.
    big = render.render_grid(recs, render.RenderStyle(size=1024, border=48, line_width=10,
                                                      antialias=False))
    cases += [
        ("downsample 4x grid: LANCZOS resize",
         lambda: big.resize((big.width // 4, big.height // 4), Image.Resampling.LANCZOS)),
        ("downsample 4x grid: reduce (box, used)", lambda: big.reduce(4)),
    ]
    if SHEEP.is_file():
        cases.append(("load_npz aaron_sheep (8000 sketches)", lambda: data.load_npz(SHEEP)))
    data.write_sketches_json(tmp / "s.json", recs)
    results = [(name, _time(fn, args.repeat)) for name, fn in cases]
    base = results[0][1]
    print(f"{'case':40s} {'ms':>10s} {'x hard png':>11s}")
    for name, ms in results:
        print(f"{name:40s} {ms:10.2f} {ms / base:11.1f}")


if __name__ == "__main__":
    main()
