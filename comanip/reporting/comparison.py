"""The comparison grid's figures: Fig. 4.7 (profiles), 4.8 (costs), 5.1 (gains), robustness."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from comanip.config import CONTROLLERS as ORDER
from comanip.episodes.analysis import PROFILE_POINTS
from comanip.reporting.figures import CONTROLLER_COLORS, plt, save


def draw(result: dict, run_dir: Path) -> list[str]:
    """The grid's figures into ``run_dir``; returns their file names."""
    rows, profiles = result["rows"], result["profiles"]
    levels = sorted({r["fault_level"] for r in rows})
    out = []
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


def fig_costs(rows: list[dict], path: Path) -> Path:
    """Fig. 4.8: scaled effort, scaled jerk and total cost per controller, 95 % intervals."""
    ids = sorted({r["id"] for r in rows})
    keys = ("effort_scaled", "jerk_scaled", "cost")
    fig, axes = plt.subplots(len(ids), 3, figsize=(13, 3.3 * len(ids)), squeeze=False)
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
            axes[g, 0].plot(x, [r["cost"] for r in sel], "o-", color=CONTROLLER_COLORS[c], label=c)
            axes[g, 1].plot(x, [r["success_rate"] for r in sel], "o-", color=CONTROLLER_COLORS[c])
        axes[g, 0].set_title(f"{human}, ID {fid}: cost")
        axes[g, 1].set_title(f"{human}, ID {fid}: success rate")
        axes[g, 1].axhline(0.9, color="0.5", ls="--", lw=1)
        for ax in axes[g]:
            ax.set_xlabel("fault level")
            ax.grid(alpha=0.3)
    return _save(fig, path, legend=axes[0, 0])
