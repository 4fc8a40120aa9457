"""Memory of the default drawer's class bank (``ScoringBank(all_classes(model))``, as the
studio and the likelihood fit build it), with the list of bound class models kept alive or
dropped after the bank is built:

    python benchmarks/bank_memory.py kept
    python benchmarks/bank_memory.py freed

RSS is read after ``malloc_trim(0)`` (glibc keeps freed memory in its arenas otherwise, so
RSS alone does not show what was released). Figures in docs/benchmarks.md.
"""

from __future__ import annotations

import ctypes
import gc
import sys

import torch

from vinci_cli.model.classes import all_classes
from vinci_cli.model.scoring import ScoringBank
from vinci_cli.model.store import load_model


def rss_mib() -> float:
    with open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            if line.startswith("VmRSS"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


def main() -> None:
    how = sys.argv[1] if len(sys.argv) > 1 else "freed"
    if how not in ("kept", "freed"):
        raise SystemExit("usage: bank_memory.py kept|freed")
    torch.set_num_threads(1)
    model = load_model("default")
    before = rss_mib()
    classes = all_classes(model)
    bank = ScoringBank(classes, dtype=torch.float32)
    if how == "freed":
        del classes
    gc.collect()
    ctypes.CDLL("libc.so.6").malloc_trim(0)
    after = rss_mib()
    print(f"{how}: the model {before:.0f} MiB; with its bank of {len(bank)} classes "
          f"{after:.0f} MiB (+{after - before:.0f})")


if __name__ == "__main__":
    main()
