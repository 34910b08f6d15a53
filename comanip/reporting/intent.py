"""The intent estimator's figures: Fig. 4.3 (confusion) and Fig. 4.4 (a trial's classes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from comanip.reporting.figures import plt, save


def fig_confusion(report: dict, path: Path) -> Path:
    """Fig. 4.3: counts, with each true class' share in parentheses."""
    cm = np.array(report["confusion"])
    share = cm / cm.sum(1, keepdims=True).clip(min=1)
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    ax.imshow(share, cmap="Blues", vmin=0, vmax=1)
    for r in range(cm.shape[0]):
        for c in range(cm.shape[1]):
            ax.text(c, r, f"{cm[r, c]}\n({100 * share[r, c]:.1f} %)", ha="center", va="center",
                    color="white" if share[r, c] > 0.5 else "black", fontsize=9)  # fmt: skip
    names = [n.replace("_", " ") for n in report["confusion_labels"]]
    ax.set_xticks(range(len(names)), names)
    ax.set_yticks(range(len(names)), names)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    ax.set_title(f"accuracy {100 * report['accuracy']:.1f} %, macro F1 {report['f1_macro']:.3f}")
    return save(fig, path)


def fig_trial(t: np.ndarray, F_h: np.ndarray, v: np.ndarray, p: np.ndarray,
              classes: tuple[str, ...], title: str, path: Path) -> Path:  # fmt: skip
    """Fig. 4.4: a trial's force and velocity (a) over the class probabilities ``p`` (b)."""
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    ax1.plot(t, F_h, color="black", label="F_h")
    ax1.set_ylabel("F_h (N)")
    axv = ax1.twinx()
    axv.plot(t, v, "--", color="tab:blue", label="v")
    axv.set_ylabel("v (m/s)", color="tab:blue")
    ax1.set_title(title)
    colors = {"accelerate": "tab:green", "decelerate": "tab:red", "no_change": "gold"}
    for c, name in enumerate(classes):
        ax2.plot(t, p[:, c], color=colors[name], label=name.replace("_", " "))
    ax2.set_ylabel("probability")
    ax2.set_xlabel("t (s)")
    ax2.legend(loc="center right", fontsize=8)
    ax2.set_ylim(-0.02, 1.02)
    return save(fig, path)
