"""The trial analysis' figures (Fig. 4.1, 4.2, 4.5 and Fitts' law) and ``summary.md``.

``analyze_store`` measures every trial of a store (:mod:`comanip.episodes.analysis`), draws
and returns the content of ``analysis.json``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from omegaconf import DictConfig

from comanip.artifacts.store import TrialStore
from comanip.episodes.analysis import (
    PROFILE_POINTS,
    conditions_in,
    fitts_by_condition,
    group_means,
    ids_in,
    profiles,
    trends,
    trial_metrics,
)
from comanip.reporting.figures import COLORS, plt, save


def fig_profiles(prof, conditions, ids, path: Path, title: str = "") -> Path:
    """Fig. 4.1: force and velocity against normalized time, mean and one-sd band."""
    s = np.linspace(0, 1, PROFILE_POINTS)
    fig, axes = plt.subplots(len(ids), 2, figsize=(10, 3.2 * len(ids)), squeeze=False)
    for r, fid in enumerate(ids):
        for c, (key, label) in enumerate((("F_h", "F_h (N)"), ("v", "v (m/s)"))):
            ax = axes[r, c]
            for cond in conditions:
                if (cond, fid) not in prof:
                    continue
                data = prof[(cond, fid)][key]
                mu, sd = data.mean(0), data.std(0)
                ax.plot(s, mu, color=COLORS[cond], label=f"G_{cond}")
                ax.fill_between(s, mu - sd, mu + sd, color=COLORS[cond], alpha=0.2)
            ax.set_title(f"ID {fid}")
            ax.set_xlabel("normalized time (t_i to t_f)")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
    axes[0, 0].legend()
    if title:
        fig.suptitle(title)
    return save(fig, path)


def fig_boxplots(per_trial, conditions, ids, path: Path) -> Path:
    """Fig. 4.2: F_ave, v_ave, overshoot and movement time per gain and ID."""
    metrics = (("F_ave", "F_ave (N)"), ("v_ave", "v_ave (m/s)"), ("overshoot", "overshoots"),
               ("movement_time", "movement time (s)"))  # fmt: skip
    fig, axes = plt.subplots(len(ids), 4, figsize=(15, 3.2 * len(ids)), squeeze=False)
    for r, fid in enumerate(ids):
        for c, (m, label) in enumerate(metrics):
            ax = axes[r, c]
            data = [_values(per_trial, cond, fid, m) for cond in conditions]
            box = ax.boxplot(data, patch_artist=True)
            for patch, cond in zip(box["boxes"], conditions, strict=True):
                patch.set_facecolor(COLORS[cond])
                patch.set_alpha(0.5)
            ax.set_xticks(range(1, len(conditions) + 1), [f"G_{c}" for c in conditions])
            ax.set_title(f"ID {fid}: {label}")
            ax.grid(alpha=0.3)
    return save(fig, path)


def fig_effort_jerk(means, conditions, ids, path: Path) -> Path:
    """Fig. 4.5: effort and jerk per gain and ID (mean, one-sd error bars)."""
    cell = {(r["condition"], r["id"]): r for r in means}
    fig, axes = plt.subplots(len(ids), 2, figsize=(9, 3.2 * len(ids)), squeeze=False)
    for r, fid in enumerate(ids):
        for c, (m, label) in enumerate((("effort", "effort (J)"), ("jerk", "jerk (m²/s⁵)"))):
            ax = axes[r, c]
            present = [k for k in conditions if (k, fid) in cell]
            ax.bar(
                range(len(present)),
                [cell[(k, fid)][m] for k in present],
                yerr=[cell[(k, fid)][f"{m}_sd"] for k in present],
                color=[COLORS[k] for k in present], alpha=0.7, capsize=4,
            )  # fmt: skip
            ax.set_xticks(range(len(present)), [f"G_{k}" for k in present])
            ax.set_title(f"ID {fid}: {label}")
            ax.grid(alpha=0.3, axis="y")
    return save(fig, path)


def fig_fitts(per_trial, fits, conditions, path: Path) -> Path:
    """Movement time against ID with the least-squares Fitts line per gain."""
    fig, ax = plt.subplots(figsize=(6, 4))
    rng = np.random.default_rng(0)  # jitter only, so points do not overlap
    for k, cond in enumerate(conditions):
        sel = [t for t in per_trial if t["condition"] == cond and not np.isnan(t["movement_time"])]
        ids = np.array([t["id"] for t in sel], dtype=float)
        mt = np.array([t["movement_time"] for t in sel])
        ax.scatter(ids + 0.08 * (k - 1) + rng.normal(0, 0.02, ids.size), mt, s=6,
                   color=COLORS[cond], alpha=0.3)  # fmt: skip
        if cond in fits:
            f = fits[cond]
            xs = np.array([min(ids) - 0.3, max(ids) + 0.3])
            ax.plot(xs, f["a"] + f["b"] * xs, color=COLORS[cond],
                    label=f"G_{cond}: MT = {f['a']:.2f} + {f['b']:.2f} ID")  # fmt: skip
    ax.set_xlabel("index of difficulty (bits)")
    ax.set_ylabel("movement time (s)")
    if fits:
        ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save(fig, path)


def _values(per_trial, cond, fid, metric) -> np.ndarray:
    vals = np.array([t[metric] for t in per_trial if t["condition"] == cond and t["id"] == fid])
    return vals[~np.isnan(vals)] if vals.size else np.array([np.nan])


# --------------------------------------------------------------------------- the whole
FIGURES = {
    "profiles": "fig4_1_profiles.png",
    "boxplots": "fig4_2_boxplots.png",
    "effort_jerk": "fig4_5_effort_jerk.png",
    "fitts": "fitts.png",
}


def analyze_store(store: TrialStore, cfg: DictConfig, out_dir: Path) -> dict:
    """Measure, aggregate, fit and draw; returns the content of ``analysis.json``."""
    per_trial = trial_metrics(store, cfg)
    means = group_means(per_trial)
    fits = fitts_by_condition(per_trial)
    conditions, ids = conditions_in(store), ids_in(store)
    fig_profiles(profiles(store), conditions, ids, out_dir / FIGURES["profiles"])
    fig_boxplots(per_trial, conditions, ids, out_dir / FIGURES["boxplots"])
    fig_effort_jerk(means, conditions, ids, out_dir / FIGURES["effort_jerk"])
    fig_fitts(per_trial, fits, conditions, out_dir / FIGURES["fitts"])
    return {
        "store": str(store.path),
        "data_hash": store.data_hash,
        "trials": len(store),
        "means": means,
        "fitts": fits,
        "trends": trends(means),
        "figures": FIGURES,
    }


def summary_markdown(result: dict) -> str:
    lines = ["# Trial analysis", "", f"Store `{result['store']}` (data hash "
             f"`{result['data_hash']}`), {result['trials']} trials.", ""]  # fmt: skip
    cols = [("success_rate", "success", 2), ("F_ave", "F_ave (N)", 1), ("v_ave", "v_ave (m/s)", 3),
            ("movement_time", "MT (s)", 2), ("overshoot", "overshoot", 2),
            ("effort", "effort (J)", 1), ("jerk", "jerk (m²/s⁵)", 2)]  # fmt: skip
    lines.append("| condition | id | trials | " + " | ".join(c[1] for c in cols) + " |")
    lines.append("|---|---:|---:|" + "---:|" * len(cols))
    for r in result["means"]:
        cells = [f"{r[k]:.{d}f} ± {r[k + '_sd']:.{d}f}" for k, _, d in cols]
        lines.append(
            f"| {r['condition']} | {r['id']} | {r['trials']} | " + " | ".join(cells) + " |"
        )
    lines += ["", "(mean ± standard deviation over trials)", "", "## Fitts' law", ""]
    lines.append("| condition | a (s) | b (s/bit) | R² |")
    lines.append("|---|---:|---:|---:|")
    for cond, f in result["fitts"].items():
        lines.append(f"| {cond} | {f['a']:.3f} | {f['b']:.3f} | {f['r2']:.2f} |")
    lines += ["", "## The thesis' trends", ""]
    for name, by in result["trends"].items():
        verdict = ", ".join(f"{k}: {'yes' if v else 'no' if v is not None else 'n/a'}"
                            for k, v in by.items())  # fmt: skip
        lines.append(f"- {name.replace('_', ' ')}: {verdict}")
    lines += ["", "## Figures", ""]
    captions = {
        "profiles": "Force and velocity against normalized time (Fig. 4.1)",
        "boxplots": "F_ave, v_ave, overshoot and movement time (Fig. 4.2)",
        "effort_jerk": "Effort and jerk (Fig. 4.5)",
        "fitts": "Movement time against ID with the Fitts fit",
    }
    for key, file in result["figures"].items():
        lines += [f"![{captions[key]}]({file})", ""]
    return "\n".join(lines)
