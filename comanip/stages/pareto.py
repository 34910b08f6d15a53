"""Reward scalers and the weight w from a Pareto analysis (thesis sections 2.3, 4.2.2; Fig. 4.6).

Effort is scaled min-max, jerk by a quantile transform (its range is too wide for min-max), each
fitted on the fixed-gain trials at three levels (``LEVELS``): the reward's 40-tick chunks
(``scalers``), the running sums since the trial's start at every chunk's end
(``running_scalers``, for ``reward.accumulate=running``) and whole trials (``trial_scalers``,
the primary cost ``cost_trial`` of the evaluation: the thesis' Fig. 4.6 scales trials). Over
trials, the scaled (effort, jerk) points form a Pareto front; for each w on a grid the trial of
lowest total cost w P + (1 - w) J in every group (by default a subject at an ID) is a "winner",
and w is chosen to put the most winners on the front (the thesis: w = 0.65, 8 of 11 on it).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from comanip.artifacts.keys import digest, section_key
from comanip.artifacts.scalers import LEVELS
from comanip.artifacts.store import TrialStore
from comanip.config import CONDITIONS as FIXED
from comanip.config import validate
from comanip.reporting.pareto import fig_pareto
from comanip.sim.reward import Scalers, chunk_measures
from comanip.utils import write_json

FORMAT = 2  # of pareto.json (2: running and trial scalers beside the chunk ones)


def chunks_per_trial(store: TrialStore, cutoff: float, chunk: int) -> dict:
    """(chunk effort, chunk jerk) of every fixed-gain trial, by trial index."""
    dt = float(store.manifest["dt"])
    per_trial: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for i, t in enumerate(store.trials):
        if t["condition"] in FIXED:
            a = store.trial(i)
            per_trial[i] = chunk_measures(a["v"], a["F_h"], dt, cutoff, chunk)
    if not per_trial:
        raise ValueError("pareto: the store has no fixed-gain trials")
    return per_trial


def scalers_of(P: np.ndarray, J: np.ndarray, n_quantiles: int) -> Scalers:
    """Min-max of the effort values, quantile transform of the jerk values."""
    q = np.quantile(J, np.linspace(0, 1, n_quantiles))
    q = np.maximum.accumulate(q + np.arange(q.size) * 1e-15)  # strictly increasing for interp
    return Scalers(float(P.min()), float(P.max()), q.tolist())


def level_values(per_trial: dict, level: str) -> tuple[np.ndarray, np.ndarray]:
    """The (P, J) samples a level's scalers are fitted on."""
    parts = list(per_trial.values())
    if level == "chunk":
        return np.concatenate([p for p, _ in parts]), np.concatenate([j for _, j in parts])
    if level == "running":
        return (np.concatenate([np.cumsum(p) for p, _ in parts]),
                np.concatenate([np.cumsum(j) for _, j in parts]))  # fmt: skip
    return np.array([p.sum() for p, _ in parts]), np.array([j.sum() for _, j in parts])


def fit_scalers(
    store: TrialStore, cutoff: float, chunk: int, n_quantiles: int = 101
) -> tuple[dict[str, Scalers], dict]:
    """Scalers of every level fitted on the fixed-gain trials, and the chunks per trial."""
    per_trial = chunks_per_trial(store, cutoff, chunk)
    fitted = {lv: scalers_of(*level_values(per_trial, lv), n_quantiles) for lv in LEVELS}
    return fitted, per_trial


def pareto_front(points: np.ndarray) -> np.ndarray:
    """Indices of the non-dominated points (both coordinates minimized)."""
    order = np.lexsort((points[:, 1], points[:, 0]))
    front, best = [], np.inf
    for i in order:
        if points[i, 1] < best:
            front.append(int(i))
            best = points[i, 1]
    return np.array(sorted(front), dtype=int)


def trial_points(per_trial: dict, scalers: Scalers, level: str) -> np.ndarray:
    """A scaled (effort, jerk) point per trial: the mean over its chunks (``chunk``) or the
    whole trial's (``trial``)."""
    idx = sorted(per_trial)
    if level == "trial":
        return np.array([[float(scalers.effort(per_trial[i][0].sum())),
                          float(scalers.jerk(per_trial[i][1].sum()))] for i in idx])  # fmt: skip
    return np.array([[float(np.mean(scalers.effort(per_trial[i][0]))),
                      float(np.mean(scalers.jerk(per_trial[i][1])))] for i in idx])  # fmt: skip


def choose_w(store: TrialStore, pts: np.ndarray, per_trial: dict, grid: list[float],
             group_by: list[str]) -> dict:  # fmt: skip
    idx = sorted(per_trial)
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
    return {"pareto": section_key(cfg, "pareto"), "env": section_key(cfg, "env"),
            "format": FORMAT}  # fmt: skip


def cache_path(cfg, data_hash: str) -> Path:
    key = digest({"data": data_hash, **settings(cfg)})
    return Path(cfg.paths.cache) / "pareto" / f"pareto-{key}.json"


# --------------------------------------------------------------------------- the command
def analyze(cfg, store: TrialStore) -> dict:
    pc = cfg.pareto
    fitted, per_trial = fit_scalers(store, float(cfg.env.jerk_cutoff), int(cfg.env.decision_ticks),
                                    int(pc.n_quantiles))  # fmt: skip
    grid = np.round(np.arange(0.0, 1.0 + 1e-9, float(pc.w_step)), 6).tolist()
    group_by = list(pc.group_by)
    # the reward's w (w=auto) from the chunk reading, as the agent is rewarded per chunk; the
    # same analysis on whole-trial points beside it (the thesis' Fig. 4.6 reading)
    result = choose_w(store, trial_points(per_trial, fitted["chunk"], "chunk"), per_trial,
                      grid, group_by)  # fmt: skip
    result["trial"] = choose_w(store, trial_points(per_trial, fitted["trial"], "trial"),
                               per_trial, grid, group_by)  # fmt: skip
    result.update({name: fitted[lv].to_dict() for lv, name in LEVELS.items()})
    result["format"] = FORMAT
    result["chunk_ticks"] = int(cfg.env.decision_ticks)
    result["data_hash"] = store.data_hash
    return result


def run(cfg, run_dir):
    validate(cfg)
    run_dir = Path(run_dir)
    store = TrialStore.load(cfg.data.store)  # prepared: an explicit path
    result = analyze(cfg, store)
    write_json(run_dir / "pareto.json", result)
    fig_pareto(result, run_dir / "fig4_6_pareto.png", "trial means of the scaled chunks")
    fig_pareto(result["trial"], run_dir / "fig4_6_pareto_trial.png", "whole trials scaled")
    for name, r in (("chunk reading", result), ("trial reading", result["trial"])):
        print(f"{name}: w = {r['w']:.2f}: {r['winners_on_front']} of {r['groups']} group "
              f"winners on the Pareto front ({len(r['front'])} trials on it)")  # fmt: skip
    return result
