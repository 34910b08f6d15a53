"""The learned person's fidelity figures: its profiles and metrics beside the stored trials'."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from comanip.episodes.analysis import PROFILE_POINTS
from comanip.reporting.figures import COLORS, plt, save


def fig_fidelity_profiles(profiles: dict, data: dict, gains: tuple[str, ...], path: Path) -> Path:
    """Fig. 4.7a beside Fig. 4.1: force and velocity, learned person vs stored trials (each a
    dict (gain, id) -> normalized profiles)."""
    ids = sorted({k[1] for k in profiles})
    s = np.linspace(0, 1, PROFILE_POINTS)
    fig, axes = plt.subplots(len(ids), 4, figsize=(16, 3.3 * len(ids)), squeeze=False)
    for r, fid in enumerate(ids):
        panels = (("data", "F_h"), ("sim", "F_h"), ("data", "v"), ("sim", "v"))
        for c, (src, key) in enumerate(panels):
            ax = axes[r, c]
            for gain in gains:
                group = (data if src == "data" else profiles).get((gain, fid), [])
                if not group:
                    continue
                arr = np.array([p[key] for p in group])
                mu, sd = arr.mean(0), arr.std(0)
                ax.plot(s, mu, color=COLORS[gain], label=f"G_{gain}")
                ax.fill_between(s, mu - sd, mu + sd, color=COLORS[gain], alpha=0.2)
            who = "stored trials" if src == "data" else "C-VAE person"
            ax.set_title(f"ID {fid}: {key} ({who})")
            ax.set_xlabel("normalized time")
            ax.grid(alpha=0.3)
    axes[0, 0].legend()
    return save(fig, path, dpi=100)


def fig_fidelity_metrics(rows: list[dict], keys: tuple[str, ...], path: Path) -> Path:
    """Per fixed-gain cell, the stored trials' and the learned person's mean of each key."""
    fig, axes = plt.subplots(1, len(keys), figsize=(3.2 * len(keys), 3.4))
    labels = [f"{r['condition']}\nID{r['id']}" for r in rows]
    x = np.arange(len(rows))
    for ax, k in zip(axes, keys, strict=True):
        ax.bar(x - 0.2, [r[f"{k}_data"] for r in rows], 0.4, label="stored trials", color="0.6")
        ax.bar(x + 0.2, [r[f"{k}_sim"] for r in rows], 0.4, label="C-VAE person", color="tab:blue")
        ax.set_xticks(x, labels, fontsize=7)
        ax.set_title(k)
        ax.grid(alpha=0.3, axis="y")
    axes[0].legend(fontsize=7)
    return save(fig, path, dpi=100)


def fig_subject_spread(rows: list[dict], keys: tuple[str, ...], band: float, path: Path) -> Path:
    """Per fixed-gain cell, the sd over people of their means: the panel's subjects against
    the learned person's people, with the +-band around the panel's and, on the people's, the
    95 % range a panel of as many of them would show."""
    fig, axes = plt.subplots(1, len(keys), figsize=(3.2 * len(keys), 3.4))
    labels = [f"{r['condition']}\nID{r['id']}" for r in rows]
    x = np.arange(len(rows))
    for ax, k in zip(axes, keys, strict=True):
        data = np.array([r[f"{k}_between_sd_data"] for r in rows])
        ax.bar(x - 0.2, data, 0.4, label="panel's subjects", color="0.6")
        sim = np.array([r[f"{k}_between_sd_sim"] for r in rows])
        ax.bar(x + 0.2, sim, 0.4, label=f"C-VAE's people ({rows[0]['people_sim']})",
               color="tab:blue")  # fmt: skip
        lo, hi = np.array([r[f"{k}_between_range_sim"] for r in rows], dtype=float).T
        ax.errorbar(x + 0.2, sim, yerr=[sim - lo, hi - sim], fmt="none", ecolor="tab:orange",
                    capsize=3, label=f"panels of {rows[0]['subjects_data']}: 95 %")  # fmt: skip
        ax.errorbar(x - 0.2, data, yerr=band * data, fmt="none", ecolor="k", capsize=3,
                    label=f"+-{band:.0%}")  # fmt: skip
        ax.set_xticks(x, labels, fontsize=7)
        ax.set_title(f"{k}: sd of people's means", fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    axes[0].legend(fontsize=7)
    return save(fig, path, dpi=100)


def fig_subject_phases(rows: list[dict], keys: tuple[str, ...], path: Path) -> Path:
    """Per fixed-gain cell, the sd over people of their means of each phase of the reach: the
    panel's subjects against the learned person's people (where they differ, not a floor)."""
    fig, axes = plt.subplots(1, len(keys), figsize=(3.2 * len(keys), 3.4))
    labels = [f"{r['condition']}\nID{r['id']}" for r in rows]
    x = np.arange(len(rows))
    for ax, k in zip(axes, keys, strict=True):
        ax.bar(x - 0.2, [r[f"{k}_between_sd_data"] for r in rows], 0.4, label="panel's subjects",
               color="0.6")  # fmt: skip
        ax.bar(x + 0.2, [r[f"{k}_between_sd_sim_mean"] for r in rows], 0.4,
               label=f"C-VAE's people ({rows[0]['people_sim']})", color="tab:blue")  # fmt: skip
        ax.set_xticks(x, labels, fontsize=7)
        ax.set_title(f"{k}: sd of people's means", fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    axes[0].legend(fontsize=7)
    return save(fig, path, dpi=100)


def fig_adaptive_fidelity(rows: list[dict], floors: dict[str, float], path: Path) -> Path:
    """Under adaptive gains: the learned person's relative error against the panel's people
    per (panel, ID, controller), one panel per metric, its floor shaded."""
    keys = list(floors)
    fig, axes = plt.subplots(1, len(keys) + 1, figsize=(3.3 * (len(keys) + 1), 3.8))
    labels = [f"{r['panel']} ID{r['id']}\n{r['controller']}" for r in rows]
    y = np.arange(len(rows))
    for ax, k in zip(axes, keys, strict=False):
        rel = np.array([100 * r[k]["rel_error"] for r in rows])
        ax.barh(y, rel, color=["tab:blue" if r[k]["within"] else "tab:red" for r in rows])
        ax.axvspan(-100 * floors[k], 100 * floors[k], color="0.9", zorder=0)
        ax.set_title(f"{k}: learned vs panel (%)", fontsize=9)
        ax.set_yticks(y, labels if ax is axes[0] else [""] * len(rows), fontsize=7)
        ax.invert_yaxis()
        ax.grid(alpha=0.3, axis="x")
    ax = axes[-1]
    gap = np.array([100 * r["success"]["gap_points"] for r in rows])
    ax.barh(y, gap, color=["tab:blue" if r["success"]["within"] else "tab:red" for r in rows])
    ax.axvspan(-3, 3, color="0.9", zorder=0)
    ax.set_title("success: learned - panel (points)", fontsize=9)
    ax.set_yticks(y, [""] * len(rows))
    ax.invert_yaxis()
    ax.grid(alpha=0.3, axis="x")
    fig.suptitle("The learned person under adaptive gains (red: outside its floor)", fontsize=10)
    return save(fig, path, dpi=100)
