"""Thesis-scale DDQN training (21000 episodes, ID 6, the C-VAE person): wall time, env ticks
per second and gradient updates per second.

    python benchmarks/train_ddqn.py [overrides ...]      e.g. agent.episodes=2000

Prerequisites (store, intent estimator, C-VAE, Pareto scalers) are resolved through the cache
first and not timed; the run dir is a temporary folder. The numbers come from the run's own
``train_metrics.json``.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import comanip
from comanip.stages.train import run


def main() -> None:
    cfg = comanip.compose(["agent=ddqn", "id=6", "logger=none", *sys.argv[1:]])
    start = time.perf_counter()
    cfg = comanip.prepare(cfg)  # builds and caches whatever is missing
    prerequisites = time.perf_counter() - start
    with tempfile.TemporaryDirectory() as tmp:
        result = run(cfg, Path(tmp))
    rows = [
        ("prerequisites (cached or built), s", f"{prerequisites:.1f}"),
        ("episodes", f"{result['episodes']}"),
        ("wall time, s", f"{result['wall_time_s']:.0f}"),
        ("  of which simulating, s", f"{result['env_time_s']:.0f}"),
        ("  of which gradient updates, s", f"{result['update_time_s']:.0f}"),
        ("env ticks per second", f"{result['ticks_per_second']:.0f}"),
        ("gradient updates", f"{result['updates']}"),
        ("gradient updates per second", f"{result['updates_per_second']:.1f}"),
    ]
    print("\n| measure | value |\n|---|---:|")
    for name, value in rows:
        print(f"| {name} | {value} |")
    final = result["final_eval"]
    print(f"\nheld-out cost ddqn {final['ddqn']['cost']:.4f} vs ann {final['ann']['cost']:.4f}")


if __name__ == "__main__":
    main()
