"""Does the fast path learn what the old one did? Thesis-scale training (21000 episodes, ID 6,
the C-VAE person) on both paths of ``train_ddqn.py`` for several seeds: final held-out cost
and success per seed, their seed-to-seed spread, and the Q values during training (figure).

    python benchmarks/fast_path_learning.py [--seeds 0,1,2] [--paths before,fast] [overrides]

Each run writes its train metrics and csv logs under
``outputs/benchmarks/fast_path_learning/<path>-seed<k>/`` (kept; a finished run is read back,
not re-trained); the table and ``q_values.png`` go next to them.
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from train_ddqn import BASE, PATHS  # noqa: E402

import comanip  # noqa: E402
from comanip.stages.train import run  # noqa: E402

OUT = Path("outputs/benchmarks/fast_path_learning")
COLORS = {"before": "tab:blue", "fast": "tab:orange"}


def train_seed(path: str, seed: int, overrides: list[str]) -> dict:
    folder = OUT / f"{path}-seed{seed}"
    done = folder / "train_metrics.json"
    if done.exists():
        return json.loads(done.read_text())
    cfg = comanip.prepare(comanip.compose([*BASE, *PATHS[path], f"seed={seed}", "logger=csv",
                                           *overrides]))  # fmt: skip
    return run(cfg, folder)


def q_curve(path: str, seed: int) -> tuple[list[float], list[float]]:
    """(episodes, mean Q of the taken actions) from the run's csv log."""
    found = list((OUT / f"{path}-seed{seed}" / "logs").rglob("train/q_value.csv"))
    rows = list(csv.reader(found[0].open())) if found else []
    points = [(float(r[0]), float(r[1])) for r in rows if r and r[0].replace(".", "").isdigit()]
    return [p[0] for p in points], [p[1] for p in points]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--paths", default="before,fast")
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    paths = args.paths.split(",")
    OUT.mkdir(parents=True, exist_ok=True)
    results = {p: {s: train_seed(p, s, args.overrides) for s in seeds} for p in paths}
    print_table(results, seeds)
    draw(results, seeds)


def print_table(results: dict, seeds: list[int]) -> None:
    print("\n| path | seed | held-out cost ddqn | ann | success | wall s |")
    print("|---|---:|---:|---:|---:|---:|")
    for p, per in results.items():
        for s in seeds:
            f = per[s]["final_eval"]
            print(f"| {p} | {s} | {f['ddqn']['cost']:.4f} | {f['ann']['cost']:.4f} | "
                  f"{f['ddqn']['success']:.2f} | {per[s]['wall_time_s']:.0f} |")  # fmt: skip
    print("\n| path | mean cost | sd over seeds | mean success |\n|---|---:|---:|---:|")
    for p, per in results.items():
        costs = [per[s]["final_eval"]["ddqn"]["cost"] for s in seeds]
        success = [per[s]["final_eval"]["ddqn"]["success"] for s in seeds]
        sd = statistics.stdev(costs) if len(costs) > 1 else float("nan")
        print(f"| {p} | {statistics.mean(costs):.4f} | {sd:.4f} | {statistics.mean(success):.2f} |")


def draw(results: dict, seeds: list[int]) -> None:
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4))
    for p in results:
        for s in seeds:
            x, q = q_curve(p, s)
            left.plot(x, q, color=COLORS.get(p), alpha=0.8, lw=1,
                      label=p if s == seeds[0] else None)  # fmt: skip
        for s in seeds:  # filled: the agent parks (success >= 0.95); hollow: it does not
            final = results[p][s]["final_eval"]["ddqn"]
            parks = final["success"] >= 0.95
            right.scatter([s], [final["cost"]], s=60, edgecolors=COLORS.get(p),
                          facecolors=COLORS.get(p) if parks else "none",
                          label=p if s == seeds[0] else None)  # fmt: skip
            right.annotate(f"{final['success']:.2f}", (s, final["cost"]), xytext=(6, -3),
                           textcoords="offset points", fontsize=8)  # fmt: skip
    left.set(title="Q value of the taken actions during training", xlabel="episodes",
             ylabel="mean Q (last sample of each batch)")  # fmt: skip
    right.set(title="final held-out cost per seed (label: success; hollow: does not park)",
              xlabel="training seed", ylabel="cost (ddqn, chunk mean)", xticks=seeds)  # fmt: skip
    left.legend()
    right.legend()
    fig.tight_layout()
    fig.savefig(OUT / "q_values.png", dpi=120)
    print(f"\nfigure: {OUT / 'q_values.png'}")


if __name__ == "__main__":
    main()
