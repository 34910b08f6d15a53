"""Time and peak memory of collecting the thesis protocol (720 trials) on the synthetic panel.

    python benchmarks/collect_protocol.py

Runs ``build_store`` into a temporary folder and prints a Markdown table: wall time, the
simulated ticks per second, and the process' peak resident memory before and after.
"""

from __future__ import annotations

import resource
import tempfile
import time
from pathlib import Path

import torch

import comanip
from comanip.artifacts.store import TrialStore
from comanip.stages.collect import build_store


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kB


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        cfg = comanip.compose([f"data.store={Path(tmp) / 'trials'}"])
        before = peak_rss_mb()
        start = time.perf_counter()
        path = build_store(cfg, progress=False)
        wall = time.perf_counter() - start
        store = TrialStore.load(path)
        after = peak_rss_mb()
        ticks = store.manifest["n_ticks"]
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    print("| trials | stored ticks | wall time (s) | ticks/s | peak RSS before / after (MB) |")
    print("|---:|---:|---:|---:|---:|")
    rss = f"{before:.0f} / {after:.0f}"
    print(f"| {len(store)} | {ticks:,} | {wall:.1f} | {ticks / wall:,.0f} | {rss} |")


if __name__ == "__main__":
    main()
