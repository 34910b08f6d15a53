"""The thesis' initial analysis of collected trials (section 4.1; Fig. 4.1, 4.2, 4.5; Fitts).

The measurements: every trial of a store measured, aggregated per (condition, id), Fitts' law
fitted per condition, the thesis' trends checked. The figures and ``summary.md`` are drawn by
:mod:`comanip.reporting.analysis`; ``comanip.analyze`` writes them into the run dir.
"""

from __future__ import annotations

import numpy as np
from omegaconf import DictConfig

from comanip.artifacts.store import TrialStore
from comanip.config import ALL_CONDITIONS
from comanip.sim.metrics import METRICS, ONSET_FRACTION, episode_metrics, fitts_fit
from comanip.sim.task import zone_width

CONDITION_ORDER = ALL_CONDITIONS
PROFILE_POINTS = 101


def conditions_in(store: TrialStore) -> list[str]:
    found = {t["condition"] for t in store.trials}
    return [c for c in CONDITION_ORDER if c in found]


def ids_in(store: TrialStore) -> list[int]:
    return sorted({t["id"] for t in store.trials})


def trial_metrics(store: TrialStore, cfg: DictConfig) -> list[dict]:
    """The metrics of docs/models.md for every trial, with its manifest fields."""
    D = float(store.manifest.get("D", cfg.task.D))
    dt = float(store.manifest["dt"])
    hold = int(round(cfg.task.hold_time / dt))
    out = []
    for i, row in enumerate(store.trials):
        a = store.trial(i)
        m = episode_metrics(
            a["x"], a["v"], a["F_h"], D=D, W=zone_width(D, row["id"]), dt=dt, hold_ticks=hold,
            jerk_cutoff=float(cfg.env.jerk_cutoff),
        )  # fmt: skip
        m.update(trial=i, subject=row["subject"], subject_label=row["subject_label"], id=row["id"],
                 condition=row["condition"])  # fmt: skip
        out.append(m)
    return out


def group_means(per_trial: list[dict]) -> list[dict]:
    """Mean and standard deviation of every metric per (condition, id)."""
    keys = sorted({(t["condition"], t["id"]) for t in per_trial}, key=_cell_order)
    rows = []
    for cond, fid in keys:
        sel = [t for t in per_trial if t["condition"] == cond and t["id"] == fid]
        row = {"condition": cond, "id": fid, "trials": len(sel)}
        for m in (*METRICS, "peak_force", "peak_speed"):
            vals = np.array([t[m] for t in sel], dtype=float)
            vals = vals[~np.isnan(vals)]  # movement time is NaN for a trial that never arrived
            name = "success_rate" if m == "success" else m
            row[name] = float(vals.mean()) if vals.size else float("nan")
            row[f"{name}_sd"] = float(vals.std(ddof=1)) if vals.size > 1 else float("nan")
        rows.append(row)
    return rows


def _cell_order(cell):
    cond, fid = cell
    return (fid, CONDITION_ORDER.index(cond) if cond in CONDITION_ORDER else 99)


def fitts_by_condition(per_trial: list[dict]) -> dict[str, dict]:
    out = {}
    for cond in CONDITION_ORDER:
        sel = [t for t in per_trial if t["condition"] == cond]
        if len({t["id"] for t in sel}) >= 2:
            out[cond] = fitts_fit([t["id"] for t in sel], [t["movement_time"] for t in sel])
    return out


def trends(means: list[dict]) -> dict[str, dict]:
    """The thesis' qualitative findings, checked on the fixed-gain means."""
    cell = {(r["condition"], r["id"]): r for r in means}
    ids = sorted({r["id"] for r in means})
    fixed = [c for c in ("min", "nom", "max") if any((c, i) in cell for i in ids)]
    out: dict[str, dict] = {}
    if len(fixed) < 2:
        return out

    def monotone(metric: str, fid: int, falling: bool) -> bool | None:
        vals = [cell[(c, fid)][metric] for c in fixed if (c, fid) in cell]
        if len(vals) < 2:
            return None
        pairs = zip(vals, vals[1:], strict=False)
        return bool(all(a > b for a, b in pairs) if falling else all(a < b for a, b in pairs))

    for metric, falling in (("F_ave", True), ("effort", True), ("jerk", False),
                            ("movement_time", True)):  # fmt: skip
        key = f"{metric}_{'falls' if falling else 'rises'}_with_gain"
        out[key] = {str(i): monotone(metric, i, falling) for i in ids}
    if len(ids) >= 2:
        lo, hi = ids[0], ids[-1]
        for metric, name in (("movement_time", "longer"), ("overshoot", "more_overshoots")):
            out[f"{name}_at_id{hi}"] = {
                c: bool(cell[(c, hi)][metric] > cell[(c, lo)][metric])
                for c in fixed if (c, lo) in cell and (c, hi) in cell
            }  # fmt: skip
    return out


# --------------------------------------------------------------------------- profiles
def normalized_profile(a: dict[str, np.ndarray], D: float, W: float,
                       keys: tuple[str, ...] = ("F_h", "v")) -> dict[str, np.ndarray]:  # fmt: skip
    """Signals (default F_h and v) resampled onto normalized time over the movement [t_i, t_f]."""
    v = a["v"]
    speed = np.abs(v)
    peak = speed.max() if speed.size else 0.0
    moving = np.flatnonzero(speed > ONSET_FRACTION * peak) if peak > 0 else np.array([0])
    t_i = int(moving[0]) if moving.size else 0
    inside = np.flatnonzero(np.abs(a["x"] - D) <= 0.5 * W)
    t_f = int(inside[0]) if inside.size else len(v) - 1
    t_f = max(t_f, t_i + 1)
    grid = np.linspace(t_i, t_f, PROFILE_POINTS)
    ticks = np.arange(len(v))
    return {k: np.interp(grid, ticks, a[k]) for k in keys}


def profiles(store: TrialStore) -> dict[tuple[str, int], dict[str, np.ndarray]]:
    D = float(store.manifest["D"])
    out: dict[tuple[str, int], dict[str, list]] = {}
    for i, row in enumerate(store.trials):
        p = normalized_profile(store.trial(i), D, zone_width(D, row["id"]))
        cell = out.setdefault((row["condition"], row["id"]), {"F_h": [], "v": []})
        cell["F_h"].append(p["F_h"])
        cell["v"].append(p["v"])
    return {k: {c: np.array(v) for c, v in d.items()} for k, d in out.items()}
