"""Gather a sweep into one table and figure: ``python -m comanip.report sweep_dir=DIR``.

Every run below DIR (a folder with ``.hydra/overrides.yaml``) contributes one row: its
overrides (``seed``, ``id``, ``reward.w``, ...) and what it measured: a training run's final
evaluation (``train_metrics.json``: the agent's and ANN-only's held-out cost, their paired
difference, episodes, wall time) or an evaluation's rows (``metrics.json``). Writes
``sweep.csv``, ``sweep.md`` and ``fig_sweep.png`` (cost against ``reward.w`` per ID when the
sweep varies w, else per run) into the run dir.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import yaml
from omegaconf import DictConfig

from comanip.config import ConfigError
from comanip.episodes.rollout import csv_text
from comanip.utils import atomic_write


def _overrides(run: Path) -> dict[str, str]:
    items = yaml.safe_load((run / ".hydra" / "overrides.yaml").read_text()) or []
    return dict(item.split("=", 1) for item in items if "=" in item)


def gather(sweep_dir: Path) -> list[dict]:
    rows = []
    for over in sorted(sweep_dir.rglob(".hydra/overrides.yaml")):
        run = over.parent.parent
        base = {"run": str(run.relative_to(sweep_dir)), **_overrides(run)}
        train = run / "train_metrics.json"
        metrics = run / "metrics.json"
        if train.exists():
            t = json.loads(train.read_text())
            f = t["final_eval"]
            rows.append({**base, "kind": "train", "episodes": t["episodes"],
                         "wall_time_s": t["wall_time_s"], "w": t.get("w"),
                         "cost_ddqn": f["ddqn"]["cost"], "cost_ddqn_ci95": f["ddqn"]["cost_ci95"],
                         "cost_ann": f["ann"]["cost"], "cost_ann_ci95": f["ann"]["cost_ci95"],
                         "cost_diff": f["cost_difference_ddqn_minus_ann"]["mean"],
                         "cost_diff_ci95": f["cost_difference_ddqn_minus_ann"]["ci95"],
                         })  # fmt: skip
        elif metrics.exists():
            for r in json.loads(metrics.read_text())["rows"]:
                rows.append({**base, "kind": "evaluate", **{k: v for k, v in r.items()
                             if not isinstance(v, list | dict)}})  # fmt: skip
    return rows


def figure(rows: list[dict], path: Path) -> Path:
    train = [r for r in rows if r["kind"] == "train"]
    fig, ax = plt.subplots(figsize=(6.5, 4))
    if train and len({r.get("reward.w", r.get("w")) for r in train}) > 1:
        for fid in sorted({r.get("id", "?") for r in train}):
            sel = [r for r in train if r.get("id", "?") == fid]
            ws = sorted({float(r.get("reward.w", r["w"])) for r in sel})
            for key, style in (("cost_ddqn", "o-"), ("cost_ann", "s--")):
                means = [np.mean([r[key] for r in sel if float(r.get("reward.w", r["w"])) == w])
                         for w in ws]  # fmt: skip
                ax.plot(ws, means, style, label=f"ID {fid} {key[5:]}")
        ax.set_xlabel("reward.w")
    else:
        names = [r["run"] for r in rows]
        values = [r.get("cost_ddqn", r.get("cost", np.nan)) for r in rows]
        ax.bar(range(len(rows)), values, color="0.4")
        ax.set_xticks(range(len(rows)), names, rotation=60, ha="right", fontsize=6)
    ax.set_ylabel("held-out cost (scaled)")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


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
    columns = sorted({k for r in rows for k in r}, key=lambda k: (k != "run", k))
    atomic_write(run_dir / "sweep.csv", lambda p: p.write_text(csv_text(rows, columns)))
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for r in rows:
        lines.append("| " + " | ".join(_cell(r.get(c)) for c in columns) + " |")
    atomic_write(run_dir / "sweep.md", lambda p: p.write_text("\n".join(lines) + "\n"))
    figure(rows, run_dir / "fig_sweep.png")
    print("\n".join(lines))
    return rows


def _cell(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return "" if v is None else str(v)
