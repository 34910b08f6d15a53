"""Fig. 4.6: the Pareto analysis' trials, front and winners."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from comanip.reporting.figures import plt, save


def fig_pareto(result: dict, path: Path, reading: str = "") -> Path:
    """Fig. 4.6: scaled effort against scaled jerk per trial, the front, and the winners."""
    pts = np.array(result["points"])
    idx = result["trials"]
    pos = {t: k for k, t in enumerate(idx)}
    front = np.array([pts[pos[t]] for t in result["front"]])
    front = front[np.argsort(front[:, 0])]
    best = next(c for c in result["counts"] if c["w"] == result["w"])
    win = np.array([pts[pos[t]] for t in best["winner_trials"]])
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.scatter(pts[:, 0], pts[:, 1], s=8, color="0.7", label="trials")
    ax.plot(front[:, 0], front[:, 1], color="0.4", lw=3, alpha=0.7, label="Pareto front")
    ax.scatter(win[:, 0], win[:, 1], s=22, color="black",
               label=f"lowest cost per group, w = {result['w']:.2f}")  # fmt: skip
    ax.set_xlabel("scaled effort (min-max)")
    ax.set_ylabel("scaled jerk (quantile)")
    ax.set_title(f"{result['winners_on_front']} of {result['groups']} winners on the front"
                 + (f" ({reading})" if reading else ""), fontsize=10)  # fmt: skip
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save(fig, path)
