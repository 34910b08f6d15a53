"""Reward scalers and the weight w from a Pareto analysis (thesis sections 2.3, 4.2.2; Fig. 4.6).

Effort and jerk are measured on 40-tick chunks of the fixed-gain trials (the reward's unit):
effort is scaled min-max, jerk by a quantile transform (its range is too wide for min-max), so
the chunk-level P and J of the reward land in [0, 1]. Over trials, the scaled (effort, jerk)
means form a Pareto front; for each w on a grid the trial of lowest total cost
w P + (1 - w) J in every group (by default a subject at an ID) is a "winner", and w is chosen
to put the most winners on the front (the thesis found w = 0.65 with 8 of 11 on the front).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from comanip.artifacts.keys import digest, section_key
from comanip.artifacts.store import TrialStore
from comanip.config import CONDITIONS as FIXED
from comanip.config import validate
from comanip.reporting.pareto import fig_pareto
from comanip.sim.reward import Scalers, chunk_measures
from comanip.utils import write_json


def fit_scalers(
    store: TrialStore, cutoff: float, chunk: int, n_quantiles: int = 101
) -> tuple[Scalers, dict]:
    """Scalers fitted on the chunks of the fixed-gain trials, and the chunks per trial."""
    dt = float(store.manifest["dt"])
    per_trial: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for i, t in enumerate(store.trials):
        if t["condition"] in FIXED:
            a = store.trial(i)
            per_trial[i] = chunk_measures(a["v"], a["F_h"], dt, cutoff, chunk)
    if not per_trial:
        raise ValueError("pareto: the store has no fixed-gain trials")
    P = np.concatenate([p for p, _ in per_trial.values()])
    J = np.concatenate([j for _, j in per_trial.values()])
    q = np.quantile(J, np.linspace(0, 1, n_quantiles))
    q = np.maximum.accumulate(q + np.arange(q.size) * 1e-15)  # strictly increasing for interp
    return Scalers(float(P.min()), float(P.max()), q.tolist()), per_trial


def pareto_front(points: np.ndarray) -> np.ndarray:
    """Indices of the non-dominated points (both coordinates minimized)."""
    order = np.lexsort((points[:, 1], points[:, 0]))
    front, best = [], np.inf
    for i in order:
        if points[i, 1] < best:
            front.append(int(i))
            best = points[i, 1]
    return np.array(sorted(front), dtype=int)


def choose_w(store: TrialStore, scalers: Scalers, per_trial: dict, grid: list[float],
             group_by: list[str]) -> dict:  # fmt: skip
    idx = sorted(per_trial)
    pts = np.array([[float(np.mean(scalers.effort(per_trial[i][0]))),
                     float(np.mean(scalers.jerk(per_trial[i][1])))] for i in idx])  # fmt: skip
    front = set(pareto_front(pts).tolist())
    groups: dict[tuple, list[int]] = {}
    for k, i in enumerate(idx):
        groups.setdefault(tuple(store.trials[i][g] for g in group_by), []).append(k)
    counts = []
    for w in grid:
        cost = w * pts[:, 0] + (1 - w) * pts[:, 1]
        winners = [min(members, key=lambda k: cost[k]) for members in groups.values()]
        counts.append({"w": float(w), "winners": len(winners),
                       "on_front": int(sum(k in front for k in winners)),
                       "winner_trials": [idx[k] for k in winners]})  # fmt: skip
    best = max(counts, key=lambda c: (c["on_front"], -abs(c["w"] - 0.5)))
    return {
        "trials": idx,
        "points": pts.tolist(),
        "front": sorted(idx[k] for k in front),
        "counts": counts,
        "w": best["w"],
        "winners_on_front": best["on_front"],
        "groups": len(groups),
    }


def settings(cfg) -> dict:
    """What the analysis depends on besides the data (its cache key): the pareto section and
    the env's (the chunk length and the jerk filter among them)."""
    return {"pareto": section_key(cfg, "pareto"), "env": section_key(cfg, "env")}


def cache_path(cfg, data_hash: str) -> Path:
    key = digest({"data": data_hash, **settings(cfg)})
    return Path(cfg.paths.cache) / "pareto" / f"pareto-{key}.json"


# --------------------------------------------------------------------------- the command
def analyze(cfg, store: TrialStore) -> dict:
    pc = cfg.pareto
    scalers, per_trial = fit_scalers(store, float(cfg.env.jerk_cutoff), int(cfg.env.decision_ticks),
                                     int(pc.n_quantiles))  # fmt: skip
    grid = np.round(np.arange(0.0, 1.0 + 1e-9, float(pc.w_step)), 6).tolist()
    result = choose_w(store, scalers, per_trial, grid, list(pc.group_by))
    result["scalers"] = scalers.to_dict()
    result["chunk_ticks"] = int(cfg.env.decision_ticks)
    result["data_hash"] = store.data_hash
    return result


def run(cfg, run_dir):
    validate(cfg)
    run_dir = Path(run_dir)
    store = TrialStore.load(cfg.data.store)  # prepared: an explicit path
    result = analyze(cfg, store)
    write_json(run_dir / "pareto.json", result)
    fig_pareto(result, run_dir / "fig4_6_pareto.png")
    print(f"w = {result['w']:.2f}: {result['winners_on_front']} of {result['groups']} group "
          f"winners on the Pareto front ({len(result['front'])} trials on it)")  # fmt: skip
    return result
