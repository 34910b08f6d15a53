"""Gather a sweep into one table and figure: ``python -m comanip.report sweep_dir=DIR``.

Every run below DIR (a folder with ``.hydra/overrides.yaml``) contributes a row: its
overrides (``seed``, ``id``, ``reward.w``, ...) and what it measured: a training run's final
evaluation (``train_metrics.json``: the agent's and ANN-only's held-out cost, their paired
difference, episodes, wall time) or an evaluation's rows (``metrics.json``). Writes
``sweep.csv`` (every column), ``sweep.md`` (the swept keys and the primary metrics;
``report_all=true``: every column) and ``fig_sweep.png`` (cost against ``reward.w`` per ID when
a train sweep varies w, else one bar per row labelled by its swept values) into the run dir.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml
from omegaconf import DictConfig

from comanip.config import ConfigError
from comanip.reporting.figures import plt, save
from comanip.utils import atomic_write, csv_text


def _overrides(run: Path) -> dict[str, str]:
    items = yaml.safe_load((run / ".hydra" / "overrides.yaml").read_text()) or []
    return dict(item.split("=", 1) for item in items if "=" in item)


def gather(sweep_dir: Path) -> list[dict]:
    rows = []
    for over in sorted(sweep_dir.rglob(".hydra/overrides.yaml")):
        run = over.parent.parent
        base = {"run": str(run.relative_to(sweep_dir)), "overrides": _overrides(run)}
        train = run / "train_metrics.json"
        metrics = run / "metrics.json"
        if train.exists():
            t = json.loads(train.read_text())
            f = t["final_eval"]
            rows.append({**base, "kind": "train", "episodes": t["episodes"],
                         "wall_time_s": t["wall_time_s"], "w": t.get("w"),
                         "cost_ddqn": f["ddqn"]["cost_trial"],
                         "cost_ddqn_ci95": f["ddqn"]["cost_trial_ci95"],
                         "success_ddqn": f["ddqn"]["success"],
                         "cost_ann": f["ann"]["cost_trial"],
                         "cost_ann_ci95": f["ann"]["cost_trial_ci95"],
                         "cost_diff": f["cost_difference_ddqn_minus_ann"]["mean"],
                         "cost_diff_ci95": f["cost_difference_ddqn_minus_ann"]["ci95"],
                         })  # fmt: skip
        elif metrics.exists():
            m = json.loads(metrics.read_text())
            for r in m["rows"]:
                rows.append({**base, "kind": "evaluate", **{k: v for k, v in r.items()
                             if not isinstance(v, list | dict)}})  # fmt: skip
            rows += [{**base, **r} for r in paired_rows(m)]
    return rows


def paired_rows(m: dict) -> list[dict]:
    """A grid's ANN+DDQN - ANN-only rows (one per person and ID, lowest fault level): the
    paired primary cost with its seed-level interval, raw effort and jerk differences, both
    success rates, the claim's verdict and the agents' training time."""
    paired = m.get("paired", [])
    level = min((p["fault_level"] for p in paired), default=0)
    pairs = {(p["human"], p["id"], p["key"]): p for p in paired
             if p["a"] == "ddqn" and p["b"] == "ann" and p["fault_level"] == level}  # fmt: skip
    rate = {(r["human"], r["id"], r["controller"]): r["success_rate"] for r in m["rows"]
            if r.get("train_seed") in ("", "all", None)
            and r.get("fault_level", 0) == level}  # fmt: skip
    verdict = {(c["person"], c["id"]): c["verdict"] for c in m.get("claims", [])
               if c["controller"] == "ddqn" and c["comparator"] == "ann"
               and c["measure"] == "cost_trial"}  # fmt: skip
    training = [t.get("wall_time_s") for t in m.get("training", {}).values()]
    out = []
    for (human, fid, key), p in sorted(pairs.items()):
        if key != "cost_trial":
            continue
        raw = {k: pairs.get((human, fid, k), {}).get("mean") for k in ("effort", "jerk")}
        out.append({"kind": "paired", "human": human, "id": fid, "cost_diff": p["mean"],
                    "cost_diff_seed_ci95": [p["seed_lo"], p["seed_hi"]], "seeds": p["seeds"],
                    "success_ddqn": rate.get((human, fid, "ddqn")),
                    "success_ann": rate.get((human, fid, "ann")),
                    "effort_diff": raw["effort"], "jerk_diff": raw["jerk"],
                    "verdict": verdict.get((human, fid)),
                    "agent_train_s": sum(t for t in training if t) or None,
                    "wall_time_s": m.get("wall_time_s")})  # fmt: skip
    return out


# the columns a sweep's table keeps (report_all=true keeps every one)
PRIMARY = {
    "train": ("episodes", "cost_ddqn", "success_ddqn", "cost_ann", "cost_diff", "cost_diff_ci95",
              "wall_time_s"),
    "evaluate": ("controller", "human", "id", "success_rate", "cost_trial", "cost_chunk",
                 "effort", "jerk", "completion_time"),
    "paired": ("human", "id", "cost_diff", "cost_diff_seed_ci95", "seeds", "success_ddqn",
               "success_ann", "effort_diff", "jerk_diff", "verdict", "agent_train_s"),
}  # fmt: skip
LABELS = {
    "cost_trial": "cost w P + (1 - w) J (trial)", "cost_chunk": "cost (chunk mean)",
    "cost_ddqn": "held-out cost_trial", "success_ddqn": "ddqn parks",
    "success_rate": "success rate", "effort": "effort (J)", "jerk": "jerk (m²/s⁵)",
    "completion_time": "completion time (s)", "movement_time": "movement time (s)",
}  # fmt: skip


def swept(rows: list[dict]) -> list[str]:
    """The override keys whose value differs between the sweep's runs (seed included)."""
    keys = sorted({k for r in rows for k in r["overrides"]})
    return [k for k in keys if len({r["overrides"].get(k) for r in rows}) > 1]


def columns(rows: list[dict], everything: bool) -> list[str]:
    if everything:
        return sorted({k for r in rows for k in r if k != "overrides"},
                      key=lambda k: (k != "run", k))  # fmt: skip
    kinds = [k for k in PRIMARY if any(r["kind"] == k for r in rows)]
    keep = [m for k in kinds for m in PRIMARY[k]]
    return [*swept(rows), *dict.fromkeys(m for m in keep if m not in swept(rows))]


def label(row: dict, keys: list[str]) -> str:
    """What a run is: its swept values (``reward.w=0.5, seed=1``), plus the row's controller
    and ID when one evaluation holds several."""
    parts = [f"{k}={row['overrides'][k]}" for k in keys if k in row["overrides"]]
    if row["kind"] == "evaluate":  # a grid's rows: which cell (unless the overrides say)
        said = {str(v) for v in row["overrides"].values()}
        parts += [f"{k}={row[k]}" for k in ("controller", "id")
                  if k not in row["overrides"] and str(row[k]) not in said]  # fmt: skip
    return ", ".join(parts) or row["run"]


def figure(rows: list[dict], path: Path) -> Path:
    """Cost against reward.w per ID when a train sweep varies w; else one bar per run (and per
    evaluated controller), labelled by what varies, with its interval."""
    keys = swept(rows)
    train = [r for r in rows if r["kind"] == "train"]
    paired = [r for r in rows if r["kind"] == "paired"]
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    if paired:  # a study: each run's paired difference per person and ID
        rows = paired
        names = [", ".join([label(r, keys), f"{r['human']} ID {r['id']}"]) for r in rows]
        mean = np.array([r["cost_diff"] for r in rows], dtype=float)
        lo, hi = (np.array([r["cost_diff_seed_ci95"][k] for r in rows], dtype=float)
                  for k in (0, 1))  # fmt: skip
        err = np.nan_to_num(np.vstack((mean - lo, hi - mean)))
        colors = ["tab:green" if h < 0 else "0.45" for h in np.nan_to_num(hi, nan=1.0)]
        ax.barh(range(len(rows)), mean, xerr=err, color=colors, capsize=3)
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_yticks(range(len(rows)), names, fontsize=8)
        ax.invert_yaxis()
        ax.set_xlabel("ANN+DDQN - ANN-only cost_trial, seed-level 95 % interval "
                      "(green: below 0)")  # fmt: skip
    elif train and "reward.w" in keys:
        for fid in sorted({str(r["overrides"].get("id", "")) for r in train}):
            sel = [r for r in train if str(r["overrides"].get("id", "")) == fid]
            ws = sorted({float(r["overrides"]["reward.w"]) for r in sel})
            for key, style, who in (("cost_ddqn", "o-", "ANN+DDQN"), ("cost_ann", "s--", "ANN")):
                means = [np.mean([r[key] for r in sel if float(r["overrides"]["reward.w"]) == w])
                         for w in ws]  # fmt: skip
                ax.plot(ws, means, style, label=f"{who}" + (f", ID {fid}" if fid else ""))
        ax.set_xlabel("reward.w")
        ax.set_ylabel(LABELS["cost_ddqn"])
        ax.legend(fontsize=8)
    else:
        metric = "cost_ddqn" if train else "cost_trial"
        names = [label(r, keys) for r in rows]
        values = [r.get(metric, np.nan) for r in rows]
        errors = [r.get(f"{metric}_ci95", 0.0) or 0.0 for r in rows]
        ax.barh(range(len(rows)), values, xerr=errors, color="0.45", capsize=3)
        ax.set_yticks(range(len(rows)), names, fontsize=8)
        ax.invert_yaxis()
        ax.set_xlabel(LABELS[metric] + ", 95 % interval")
        ax.set_ylabel(", ".join(keys) if keys else "run")
    ax.set_title(f"{len(rows)} rows of the sweep")
    ax.grid(alpha=0.3)
    fig.set_size_inches(7.5, max(3.0, 1.2 + 0.32 * len(rows)))
    return save(fig, path, dpi=100)


TITLES = {
    "train": "Training runs",
    "evaluate": "Evaluated cells",
    "paired": "ANN+DDQN - ANN-only (paired cost_trial, seed-level 95 % interval)",
}


def tables(rows: list[dict], everything: bool) -> str:
    """One table, or with several kinds of rows (a grid's cells and its paired differences)
    one titled table per kind."""
    kinds = [k for k in PRIMARY if any(r["kind"] == k for r in rows)]
    if len(kinds) == 1 or everything:
        return markdown(rows, columns(rows, everything))
    parts = []
    for kind in kinds:
        sel = [r for r in rows if r["kind"] == kind]
        parts.append(f"## {TITLES[kind]}\n\n" + markdown(sel, columns(sel, False)))
    return "\n".join(parts)


def markdown(rows: list[dict], cols: list[str]) -> str:
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join(_cell(_get(r, c)) for c in cols) + " |")
    return "\n".join(lines) + "\n"


def _get(row: dict, key: str):
    return row["overrides"].get(key, row.get(key)) if key in row["overrides"] else row.get(key)


def run(cfg: DictConfig, run_dir: Path) -> list[dict]:
    if not cfg.sweep_dir:
        raise ConfigError("sweep_dir", "give the sweep's folder: sweep_dir=outputs/multirun/...")
    sweep = Path(cfg.sweep_dir)
    if not sweep.is_dir():
        raise ConfigError("sweep_dir", f"no folder at {sweep}")
    rows = gather(sweep)
    if not rows:
        raise ConfigError("sweep_dir", f"no finished runs (train_metrics.json or metrics.json) "
                          f"under {sweep}")  # fmt: skip
    run_dir = Path(run_dir)
    everything = columns(rows, True)
    flat = [{**{k: _get(r, k) for k in everything}, **r["overrides"]} for r in rows]
    atomic_write(run_dir / "sweep.csv", lambda p: p.write_text(csv_text(flat, everything)))
    table = tables(rows, bool(cfg.report_all))
    atomic_write(run_dir / "sweep.md", lambda p: p.write_text(table))
    figure(rows, run_dir / "fig_sweep.png")
    print(table, end="")
    return rows


def _cell(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list) and all(isinstance(x, float) for x in v):  # an interval
        return "[" + ", ".join(f"{x:+.4g}" for x in v) + "]"
    return "" if v is None else str(v)
