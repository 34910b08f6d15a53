"""Does the fast path learn what the default one does? The comparison's own training (ID 6,
the learned person, 21000 episodes, validation every 1000 episodes and the selected
``best.pt``) on both paths for several seeds, each scored on the primary cost.

    python benchmarks/fast_path_learning.py [--seeds 0,1,2] [--paths before,fast] [overrides]

``before`` is the trainer's defaults (128 episodes at once, 256 fp32 updates per batch), ``fast``
the comparison's (``experiment=thesis_comparison``: 1024 at once, 1024 bf16 updates). Each path
is one comparison grid (ANN-only and ANN+DDQN on the validation and the held-out people), so
its agents are the cache's (trained on demand, two at a time, by the grid). Prints, per seed,
the selected policy's validation cost and success and the held-out paired difference against
ANN-only; per path, the mean and the seed-to-seed sd; draws the Q values of the taken actions
during training and the validation curves (``fast_path_learning.png``). Outputs go to
``outputs/benchmarks/fast_path_learning/<path>/`` (each a grid's run dir).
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
import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402

import comanip  # noqa: E402
from comanip.agents.policies import make_policy  # noqa: E402
from comanip.episodes.env import make_env  # noqa: E402
from comanip.evaluation.comparison import cell_config, run_grid, write_grid  # noqa: E402

OUT = Path("outputs/benchmarks/fast_path_learning")
GRID = ["experiment=thesis_comparison", "eval.ids=[6]", "eval.controllers=[ann,ddqn]",
        "eval.humans=[validation,heldout]"]  # fmt: skip
STATES_EPISODES = 100  # ANN-only episodes on validation people whose observations the Q's share
PATHS = {
    "before": ["agent.envs=128", "agent.updates_per_batch=256", "agent.precision=fp32"],
    "fast": [],  # the comparison's own settings
}
COLORS = {"before": "tab:blue", "fast": "tab:orange"}


def run_path(path: str, seeds: list[int], overrides: list[str]) -> dict:
    """The grid of one path (its missing agents trained first); its paired rows and agents."""
    seeds_ = ",".join(str(s) for s in seeds)
    cfg = comanip.compose([*GRID, *PATHS[path], f"eval.train_seeds=[{seeds_}]", *overrides])
    folder = OUT / path
    result = run_grid(cfg, folder)
    out = write_grid(folder, result, cfg)
    return {"paired": out["paired"], "training": result["training"], "cfg": cfg,
            "artifacts": result["artifacts"]}


def shared_states(cfg, arts: dict) -> torch.Tensor:
    """The observations of every decision of ANN-only episodes on the validation people: one
    set of states on which every agent's Q values are compared."""
    cell = cell_config(cfg, arts, "ann", "validation", 6, 0.0, 0)
    env = make_env(cell, batch_size=STATES_EPISODES, seed=int(cfg.seed) + 7)
    td = env.rollout(env.max_steps, make_policy(cell), break_when_any_done=False)
    alive = ~td["next", "done"].squeeze(-1)  # decisions of episodes still running
    return td["obs"][alive]


def q_values(cfg, arts: dict, seed: int, checkpoint: str, states: torch.Tensor) -> dict:
    """Mean over the shared states of the agent's greedy Q and of all its action values."""
    cell = cell_config(cfg, arts, "ddqn", "validation", 6, 0.0, seed)
    cell.agent.checkpoint = checkpoint
    with torch.no_grad():
        q = make_policy(cell)(TensorDict({"obs": states}, batch_size=[len(states)]))
    values = q["action_value"]
    return {"q_greedy": float(values.max(-1).values.mean()), "q_mean": float(values.mean())}


def held_out(paired: list[dict], seed: int) -> float:
    """The seed's held-out ddqn - ann ``cost_trial`` (ID 6)."""
    p = next(q for q in paired if q["human"] == "heldout" and q["key"] == "cost_trial"
             and q["a"] == "ddqn" and q["b"] == "ann")  # fmt: skip
    return float(p["per_seed"][str(seed)])


def q_curve(checkpoint: str) -> tuple[list[float], list[float]]:
    """(episodes, mean Q of the taken actions) from the agent's csv training log."""
    run = Path(checkpoint).parent.parent
    found = list((run / "logs").rglob("train/q_value.csv"))
    rows = list(csv.reader(found[0].open())) if found else []
    points = [(float(r[0]), float(r[1])) for r in rows if r and r[0].replace(".", "").isdigit()]
    return [p[0] for p in points], [p[1] for p in points]


def seed_rows(results: dict, seeds: list[int]) -> list[dict]:
    first = next(iter(results.values()))
    states = shared_states(first["cfg"], first["artifacts"])
    rows = []
    for path, res in results.items():
        for s in seeds:
            t = res["training"][f"id6-seed{s}"]
            best = t.get("best") or {}
            q = q_values(res["cfg"], res["artifacts"], s, t["checkpoint"], states)
            rows.append({"path": path, "seed": s, **q, "validation_cost": best.get("cost_trial"),
                         "validation_success": best.get("success"),
                         "picked_after": best.get("episodes_trained"),
                         "heldout_diff": held_out(res["paired"], s),
                         "wall_time_s": t.get("wall_time_s"), "checkpoint": t["checkpoint"]})
    return rows


def print_tables(rows: list[dict]) -> None:
    print("\n| path | seed | validation cost_trial (selected) | success | picked after (episodes) "
          "| held-out ddqn - ann | greedy Q / mean Q (shared states) | training wall s |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['path']} | {r['seed']} | {r['validation_cost']:.4f} | "
              f"{r['validation_success']:.2f} | {r['picked_after']} | {r['heldout_diff']:+.4f} | "
              f"{r['q_greedy']:.3f} / {r['q_mean']:.3f} | {r['wall_time_s']:.0f} |")  # fmt: skip
    print("\n| path | seeds | validation cost: mean | sd over seeds | held-out diff: mean | sd |")
    print("|---|---:|---:|---:|---:|---:|")
    for path in dict.fromkeys(r["path"] for r in rows):
        mine = [r for r in rows if r["path"] == path]
        v = [r["validation_cost"] for r in mine]
        h = [r["heldout_diff"] for r in mine]
        sd = (statistics.stdev(v), statistics.stdev(h)) if len(mine) > 1 else (0.0, 0.0)
        print(f"| {path} | {len(mine)} | {statistics.mean(v):.4f} | {sd[0]:.4f} | "
              f"{statistics.mean(h):+.4f} | {sd[1]:.4f} |")  # fmt: skip


def draw(results: dict, rows: list[dict]) -> Path:
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4))
    for path, res in results.items():
        for k, t in enumerate(res["training"].values()):
            x, q = q_curve(t["checkpoint"])
            left.plot(x, q, color=COLORS.get(path), alpha=0.8, lw=1,
                      label=path if k == 0 else None)  # fmt: skip
            curve = t.get("curve", [])
            right.plot([c["episodes_trained"] for c in curve], [c["cost_trial"] for c in curve],
                       color=COLORS.get(path), alpha=0.8, lw=1,
                       label=path if k == 0 else None)  # fmt: skip
    left.set(title="Q value of the taken actions during training", xlabel="episodes",
             ylabel="mean Q (last sample of each batch)")  # fmt: skip
    right.set(title="validation cost_trial during training (one line a seed)",
              xlabel="episodes", ylabel="cost_trial, validation people")  # fmt: skip
    left.legend()
    right.legend()
    fig.tight_layout()
    target = OUT / "fast_path_learning.png"
    fig.savefig(target, dpi=120)
    plt.close(fig)
    return target


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--paths", default="before,fast")
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    OUT.mkdir(parents=True, exist_ok=True)
    results = {p: run_path(p, seeds, args.overrides) for p in args.paths.split(",")}
    rows = seed_rows(results, seeds)
    (OUT / "seeds.json").write_text(json.dumps(rows, indent=1))
    print_tables(rows)
    print(f"\nfigure: {draw(results, rows)}")


if __name__ == "__main__":
    main()
