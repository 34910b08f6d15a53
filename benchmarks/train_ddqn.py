"""Thesis-scale DDQN training (21000 episodes, ID 6, the C-VAE person), today's path and the
fast one side by side in one run: wall time, its simulation and update shares, rates.

    python benchmarks/train_ddqn.py                          # both paths, thesis scale
    python benchmarks/train_ddqn.py --paths fast agent.episodes=2000
    python benchmarks/train_ddqn.py --paths fast,compiled
    python benchmarks/train_ddqn.py --baseline-src /path/to/older/checkout

Paths (overrides on ``agent=ddqn id=6``):

- ``before``: the defaults (the settings from before the speed work): 128 episodes at once,
  256 updates per batch, fp32 updates;
- ``fast``: ``experiment=fast_training``: bf16 updates, 1024 episodes at once, 1024 updates
  per batch (half the updates per decision);
- ``compiled``: ``fast`` with the compiled tick (``env.compile=true``; opt-in: ``--paths
  fast,compiled``).

``--baseline-src`` also runs ``before`` in a subprocess on another checkout of the package
(its code, these settings), so that the code's own changes are measured too. Prerequisites
(store, intent estimator, C-VAE, Pareto scalers) are resolved through the cache first and not
timed; each run's dir is a temporary folder and the numbers come from its
``train_metrics.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import comanip
from comanip.stages.train import run

BASE = ["agent=ddqn", "id=6", "logger=none", "train.progress=false"]
PATHS = {
    "before": ["agent.envs=128", "agent.updates_per_batch=256", "agent.precision=fp32"],
    "fast": ["experiment=fast_training"],
    "compiled": ["experiment=fast_training", "env.compile=true"],
}


def train_once(overrides: list[str]) -> dict:
    cfg = comanip.prepare(comanip.compose([*BASE, *overrides]))
    with tempfile.TemporaryDirectory() as tmp:
        return run(cfg, Path(tmp))


def train_elsewhere(src: Path, overrides: list[str]) -> dict:
    """The same training on the checkout at ``src`` (its package first on the path)."""
    code = ("import json, sys, tempfile; from pathlib import Path; import comanip; "
            "from comanip.stages.train import run; "
            "cfg = comanip.prepare(comanip.compose(sys.argv[1:])); "
            "d = tempfile.mkdtemp(); r = run(cfg, Path(d)); "
            "print('RESULT ' + json.dumps({k: r[k] for k in ('episodes', 'wall_time_s', "
            "'env_time_s', 'update_time_s', 'ticks_per_second', 'updates', "
            "'updates_per_second', 'final_eval')}))")  # fmt: skip
    env = dict(os.environ, PYTHONPATH=str(src))
    out = subprocess.run([sys.executable, "-c", code, *BASE, *overrides], env=env, text=True,
                         capture_output=True, cwd=src, check=True)  # fmt: skip
    line = next(x for x in out.stdout.splitlines() if x.startswith("RESULT "))
    return json.loads(line[len("RESULT "):])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--paths", default="before,fast",
                        help="comma-separated: before, fast, compiled")
    parser.add_argument("--baseline-src", type=Path, default=None,
                        help="a checkout of an earlier commit: run 'before' on its code too")
    parser.add_argument("overrides", nargs="*", help="applied to every path")
    args = parser.parse_args()
    start = time.perf_counter()
    comanip.prepare(comanip.compose([*BASE, *args.overrides]))  # builds what is missing
    print(f"prerequisites (cached or built): {time.perf_counter() - start:.1f} s", flush=True)
    results = {}
    if args.baseline_src is not None:
        results["before, earlier code"] = train_elsewhere(
            args.baseline_src.resolve(), [*PATHS["before"], *args.overrides])
    for name in args.paths.split(","):
        results[name] = train_once([*PATHS[name], *args.overrides])
        print(f"{name}: {results[name]['wall_time_s']:.0f} s", flush=True)
    print_table(results)


def _picked(r: dict) -> str:
    best = (r.get("selection") or {}).get("best") or {}
    if not best:
        return "-"
    return (f"{best.get('episodes_trained', '-')} episodes / {best['cost_trial']:.4f}, "
            f"{best['success']:.0%}")  # fmt: skip


def print_table(results: dict[str, dict]) -> None:
    names = list(results)
    rows = [
        ("episodes", lambda r: f"{r['episodes']}"),
        ("wall time, s", lambda r: f"{r['wall_time_s']:.0f}"),
        ("  simulating, s", lambda r: f"{r['env_time_s']:.0f}"),
        ("  gradient updates, s", lambda r: f"{r['update_time_s']:.0f}"),
        ("env ticks per second", lambda r: f"{r['ticks_per_second']:,.0f}"),
        ("gradient updates", lambda r: f"{r['updates']}"),
        ("gradient updates per second", lambda r: f"{r['updates_per_second']:.1f}"),
        ("final policy: cost_trial ddqn / ann", lambda r: (
            f"{r['final_eval']['ddqn']['cost_trial']:.4f} / "
            f"{r['final_eval']['ann']['cost_trial']:.4f}")),
        ("final policy parks", lambda r: f"{r['final_eval']['ddqn']['success']:.0%}"),
        ("best.pt: picked after / validation cost_trial, parks", lambda r: _picked(r)),
    ]  # fmt: skip
    print("\n| measure | " + " | ".join(names) + " |")
    print("|---|" + "---:|" * len(names))
    for label, cell in rows:
        print(f"| {label} | " + " | ".join(cell(results[n]) for n in names) + " |")
    if "before" in results and "fast" in results:
        b, f = results["before"], results["fast"]
        print(f"\nfast vs before: wall {b['wall_time_s'] / f['wall_time_s']:.2f}x, simulation "
              f"{b['env_time_s'] / f['env_time_s']:.2f}x, updates "
              f"{b['update_time_s'] / f['update_time_s']:.2f}x")  # fmt: skip


if __name__ == "__main__":
    main()
