"""The comparison grid's figures: Fig. 4.7 (profiles), 4.8 (costs), 5.1 (gains), robustness,
and what the thesis could not show: the learned agent per training seed and its validation
learning curves."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from comanip.config import CONTROLLERS as ORDER
from comanip.episodes.analysis import PROFILE_POINTS
from comanip.reporting.figures import CONTROLLER_COLORS, plt, save


def draw(result: dict, run_dir: Path, vs_ann: list[dict] | None = None) -> list[str]:
    """The grid's figures into ``run_dir``; returns their file names."""
    rows, profiles = result["rows"], result["profiles"]
    levels = sorted({r["fault_level"] for r in rows})
    out = []
    if any(r["controller"] == "ddqn" and r["train_seed"] not in ("", "all") for r in rows):
        out.append(fig_seeds(rows, vs_ann or [], run_dir / "fig_seeds.png"))
    curves = [t for t in result.get("training", {}).values() if t.get("curve")]
    if curves:
        out.append(fig_learning(curves, run_dir / "fig_learning_curves.png"))
    if len(levels) > 1:
        out.append(fig_robustness(rows, run_dir / "fig_robustness.png"))
    level = levels[0]
    for human in sorted({r["human"] for r in rows}):
        pooled = [r for r in rows if r["human"] == human and r["fault_level"] == level
                  and r["train_seed"] in ("", "all")]  # fmt: skip
        prof = {k: v for k, v in profiles.items() if k[1] == human and k[3] == level}
        eps = [e for e in result["episodes"] if e["human"] == human and e["fault_level"] == level]
        out.append(fig_profiles(prof, eps, run_dir / f"fig4_7_profiles_{human}.png"))
        out.append(fig_costs(pooled, run_dir / f"fig4_8_costs_{human}.png"))
        out.append(fig_costs(pooled, run_dir / f"fig_completion_{human}.png", COMPLETION))
        out.append(fig_gains(prof, run_dir / f"fig5_1_gain_{human}.png"))
    return [Path(p).name for p in out]


def _save(fig, path: Path, legend=None) -> Path:
    if legend is not None:
        legend.legend(fontsize=7)
    return save(fig, path, dpi=90)


def _ids(keys) -> list[int]:
    return sorted({k[2] for k in keys})


def fig_profiles(prof: dict, episodes: list[dict], path: Path) -> Path:
    """Fig. 4.7: force and velocity against normalized time per controller, and box plots of
    F_ave and v_ave."""
    ids = _ids(prof)
    s = np.linspace(0, 1, PROFILE_POINTS)
    fig, axes = plt.subplots(len(ids), 4, figsize=(17, 3.4 * len(ids)), squeeze=False)
    for r, fid in enumerate(ids):
        mine = {k[0]: v for k, v in prof.items() if k[2] == fid}
        present = [c for c in ORDER if c in mine]
        for c in present:
            group = mine[c]
            for col, key in ((0, "F_h"), (1, "v")):
                arr = np.array([p[key] for p in group])
                axes[r, col].plot(s, arr.mean(0), color=CONTROLLER_COLORS[c], label=c)
        for col, key, unit in ((0, "F_h", "N"), (1, "v", "m/s")):
            axes[r, col].set_title(f"ID {fid}: {key} ({unit})")
            axes[r, col].set_xlabel("normalized time")
            axes[r, col].grid(alpha=0.3)
        for col, key in ((2, "F_ave"), (3, "v_ave")):
            data = [[e[key] for e in episodes if e["controller"] == c and e["id"] == fid
                     and np.isfinite(e[key])] for c in present]  # fmt: skip
            axes[r, col].boxplot(data, tick_labels=present)
            axes[r, col].set_title(f"ID {fid}: {key}")
            axes[r, col].tick_params(axis="x", labelsize=7)
            axes[r, col].grid(alpha=0.3, axis="y")
    return _save(fig, path, legend=axes[0, 0])


COSTS = ("effort_scaled", "jerk_scaled", "cost_trial", "success_rate")
COMPLETION = ("success_rate", "completion_time", "time_to_zone")


def fig_costs(rows: list[dict], path: Path, keys: tuple[str, ...] = COSTS) -> Path:
    """Fig. 4.8: scaled effort, scaled jerk and total cost per trial, and the success rate,
    per controller, 95 % intervals (or other ``keys``: the completion figure)."""
    ids = sorted({r["id"] for r in rows})
    fig, axes = plt.subplots(len(ids), len(keys), figsize=(4.3 * len(keys), 3.3 * len(ids)),
                             squeeze=False)  # fmt: skip
    for r, fid in enumerate(ids):
        sel = sorted(
            [x for x in rows if x["id"] == fid], key=lambda x: ORDER.index(x["controller"])
        )
        names = [x["controller"] for x in sel]
        for col, key in enumerate(keys):
            mean = np.array([x[key] for x in sel])
            err = np.array([[m - x[f"{key}_lo"], x[f"{key}_hi"] - m] for m, x in zip(mean, sel,
                            strict=True)]).T  # fmt: skip
            axes[r, col].bar(names, mean, yerr=np.nan_to_num(err), capsize=3,
                             color=[CONTROLLER_COLORS[n] for n in names])  # fmt: skip
            axes[r, col].set_title(f"ID {fid}: {key}")
            axes[r, col].tick_params(axis="x", labelsize=7)
            axes[r, col].grid(alpha=0.3, axis="y")
    return _save(fig, path)


def fig_gains(prof: dict, path: Path) -> Path:
    """Fig. 5.1: G_H against normalized time per controller (mean and one-sd band)."""
    ids = _ids(prof)
    s = np.linspace(0, 1, PROFILE_POINTS)
    fig, axes = plt.subplots(1, len(ids), figsize=(6 * len(ids), 3.6), squeeze=False)
    for col, fid in enumerate(ids):
        ax = axes[0, col]
        for (c, _, i, _), group in sorted(prof.items(), key=lambda kv: ORDER.index(kv[0][0])):
            if i != fid:
                continue
            arr = np.array([p["G_H"] for p in group])
            ax.plot(s, arr.mean(0), color=CONTROLLER_COLORS[c], label=c)
            ax.fill_between(s, arr.mean(0) - arr.std(0), arr.mean(0) + arr.std(0),
                            color=CONTROLLER_COLORS[c], alpha=0.12)  # fmt: skip
        ax.set_title(f"ID {fid}: G_H")
        ax.set_xlabel("normalized time")
        ax.grid(alpha=0.3)
    return _save(fig, path, legend=axes[0, 0])


def fig_robustness(rows: list[dict], path: Path) -> Path:
    """Cost and success rate against the fault level, per controller (pooled seeds)."""
    pooled = [r for r in rows if r["train_seed"] in ("", "all")]
    groups = sorted({(r["human"], r["id"]) for r in pooled})
    fig, axes = plt.subplots(len(groups), 2, figsize=(11, 3.4 * len(groups)), squeeze=False)
    for g, (human, fid) in enumerate(groups):
        for c in ORDER:
            sel = sorted([r for r in pooled if r["controller"] == c and r["human"] == human
                          and r["id"] == fid], key=lambda r: r["fault_level"])  # fmt: skip
            if not sel:
                continue
            x = [r["fault_level"] for r in sel]
            axes[g, 0].plot(x, [r["cost_trial"] for r in sel], "o-", color=CONTROLLER_COLORS[c],
                            label=c)  # fmt: skip
            axes[g, 1].plot(x, [r["success_rate"] for r in sel], "o-", color=CONTROLLER_COLORS[c])
        axes[g, 0].set_title(f"{human}, ID {fid}: cost_trial")
        axes[g, 1].set_title(f"{human}, ID {fid}: success rate")
        axes[g, 1].axhline(0.9, color="0.5", ls="--", lw=1)
        for ax in axes[g]:
            ax.set_xlabel("fault level")
            ax.grid(alpha=0.3)
    return _save(fig, path, legend=axes[0, 0])


def fig_seeds(rows: list[dict], vs_ann: list[dict], path: Path) -> Path:
    """Per training seed of ANN+DDQN, per person and ID: its paired cost_trial difference to
    ANN-only (left) and its success rate (right), the pooled mean as a line."""
    level = min(r["fault_level"] for r in rows)
    groups = sorted({(r["human"], r["id"]) for r in rows if r["controller"] == "ddqn"})
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), squeeze=False)
    for g, (human, fid) in enumerate(groups):
        x = g + np.zeros(1)
        pair = next((p for p in vs_ann if p["key"] == "cost_trial" and p["human"] == human
                     and p["id"] == fid and p["fault_level"] == level), None)  # fmt: skip
        if pair is not None:
            vals = np.array(list(pair["per_seed"].values()))
            axes[0, 0].scatter(x.repeat(vals.size), vals, color="C3", s=22, zorder=3)
            axes[0, 0].hlines(pair["mean"], g - 0.3, g + 0.3, color="k")
        seeds = [r for r in rows if r["controller"] == "ddqn" and r["human"] == human
                 and r["id"] == fid and r["fault_level"] == level
                 and r["train_seed"] not in ("", "all")]  # fmt: skip
        rates = np.array([r["success_rate"] for r in seeds])
        axes[0, 1].scatter(x.repeat(rates.size), rates, color="C3", s=22, zorder=3)
        ann = [r for r in rows if r["controller"] == "ann" and r["human"] == human
               and r["id"] == fid and r["fault_level"] == level]  # fmt: skip
        if ann:
            axes[0, 1].hlines(ann[0]["success_rate"], g - 0.3, g + 0.3, color="C1",
                              label="ANN-only" if g == 0 else None)  # fmt: skip
    labels = [f"{h}\nID {i}" for h, i in groups]
    for ax in axes[0]:
        ax.set_xticks(range(len(groups)), labels)
        ax.grid(alpha=0.3, axis="y")
    axes[0, 0].axhline(0.0, color="0.5", lw=1)
    axes[0, 0].set_title("cost_trial, ddqn - ann per training seed (line: mean)")
    axes[0, 1].axhline(0.95, color="0.5", ls="--", lw=1)
    axes[0, 1].set_title("success rate per training seed")
    return _save(fig, path, legend=axes[0, 1] if any(
        r["controller"] == "ann" for r in rows) else None)  # fmt: skip


def fig_learning(curves: list[dict], path: Path) -> Path:
    """Validation cost_trial and success against training episodes, per ID: each seed (grey),
    the mean over seeds and its min-max band (interpolated onto common episode counts), each
    seed's selected evaluation marked."""
    ids = sorted({t["id"] for t in curves})
    fig, axes = plt.subplots(len(ids), 2, figsize=(11, 3.3 * len(ids)), squeeze=False)
    for r, fid in enumerate(ids):
        mine = [t for t in curves if t["id"] == fid]
        for col, key in ((0, "cost_trial"), (1, "success")):
            ax = axes[r, col]
            for t in mine:
                x = [c["episodes_trained"] for c in t["curve"]]
                ax.plot(x, [c[key] for c in t["curve"]], color="0.6", lw=0.8)
                if t.get("best"):
                    ax.scatter([t["best"]["episodes_trained"]], [t["best"][key]], color="C3",
                               s=18, zorder=3)  # fmt: skip
            # the seeds evaluate at different episode counts: compare them on a common grid
            lo = max(t["curve"][0]["episodes_trained"] for t in mine)
            hi = min(t["curve"][-1]["episodes_trained"] for t in mine)
            x = np.linspace(lo, hi, 50) if hi > lo else np.array([lo])
            stack = np.array([np.interp(x, [c["episodes_trained"] for c in t["curve"]],
                                        [c[key] for c in t["curve"]]) for t in mine])  # fmt: skip
            ax.plot(x, stack.mean(0), color="C3", lw=2, label=f"mean of {len(mine)} seeds")
            ax.fill_between(x, stack.min(0), stack.max(0), color="C3", alpha=0.15)
            ax.set_title(f"ID {fid}: validation {key}")
            ax.set_xlabel("training episodes")
            ax.grid(alpha=0.3)
        axes[r, 1].axhline(0.95, color="0.5", ls="--", lw=1)
    return _save(fig, path, legend=axes[0, 0])
