"""The thesis' initial analysis of collected trials (section 4.1; Fig. 4.1, 4.2, 4.5; Fitts).

``analyze_store`` measures every trial of a store, aggregates per (condition, id), fits Fitts'
law per condition, checks the thesis' trends and draws the figures; ``comanip.analyze`` writes
them with ``summary.md`` and ``analysis.json`` into the run dir.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; never needs a display
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from omegaconf import DictConfig  # noqa: E402

from comanip.artifacts.store import TrialStore  # noqa: E402
from comanip.config import ALL_CONDITIONS  # noqa: E402
from comanip.sim.metrics import METRICS, ONSET_FRACTION, episode_metrics, fitts_fit  # noqa: E402
from comanip.sim.task import zone_width  # noqa: E402

CONDITION_ORDER = ALL_CONDITIONS
COLORS = {"min": "tab:blue", "nom": "tab:green", "max": "tab:red", "adaptive": "tab:purple"}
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


# --------------------------------------------------------------------------- figures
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
    return _save(fig, path)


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
    return _save(fig, path)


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
    return _save(fig, path)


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
    return _save(fig, path)


def _values(per_trial, cond, fid, metric) -> np.ndarray:
    vals = np.array([t[metric] for t in per_trial if t["condition"] == cond and t["id"] == fid])
    return vals[~np.isnan(vals)] if vals.size else np.array([np.nan])


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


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
