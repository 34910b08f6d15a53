"""Evaluate a controller: ``python -m comanip.evaluate agent=fixed_nom id=4 eval.episodes=64``.

Writes ``metrics.json`` (``{"rows": [...]}``), ``metrics.csv``, ``episodes.csv`` and
``traces.npz`` into the Hydra run dir and prints the table.
"""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
from omegaconf import DictConfig

from comanip import CONF_PATH, components
from comanip.config import validate
from comanip.utils import entry, run_command, seed_everything

log = logging.getLogger(__name__)


def run(cfg: DictConfig, run_dir: Path) -> list[dict]:
    from comanip.agents.policies import controller_name
    from comanip.episodes.rollout import evaluate_config, format_table, write_outputs
    from comanip.loggers import close_logger, log_rows, make_logger
    from comanip.stages.resolve import prepare

    validate(cfg)
    seed_everything(int(cfg.seed))
    if cfg.eval.controllers:  # a grid of cells: controllers x ids x people x fault levels
        return run_comparison(cfg, run_dir)
    cfg = prepare(cfg, say=log.info)
    rows, per_episode, eps = evaluate_config(cfg)
    write_outputs(run_dir, rows, per_episode, eps if cfg.eval.traces else None)
    logger = make_logger(cfg, run_dir, exp_name=f"evaluate_{controller_name(cfg)}_id{cfg.id}")
    log_rows(logger, "eval", rows)
    close_logger(logger)
    print(format_table(rows))
    log.info("wrote %s", run_dir / "metrics.json")
    return rows


def run_comparison(cfg: DictConfig, run_dir: Path) -> list[dict]:
    from comanip.evaluation.claims import summarize
    from comanip.evaluation.comparison import run_grid, write_grid
    from comanip.loggers import close_logger, log_rows, make_logger

    result = run_grid(cfg, run_dir, say=log.info)
    out = write_grid(run_dir, result, cfg)
    logger = make_logger(cfg, run_dir, exp_name="evaluate_grid")
    log_rows(logger, "eval", out["rows"])
    close_logger(logger)
    cols = ("cost_trial", "cost_chunk", "effort", "jerk", "success_rate")
    for r in out["rows"]:
        print(
            f"{r['controller']:<10} {r['human']:<10} ID {r['id']} faults {r['fault_level']:<4} "
            f"seed {r['train_seed'] or '-':<4} " + "  ".join(f"{k} {r[k]:.4g}" for k in cols)
        )
    for c in summarize(out["claims"]):  # claims.json and report.md have every comparison
        print(f"{c['person']}, ID {c['id']}: {c['claim']}: {c['reproduced_rows']} of {c['rows']} "
              f"comparisons reproduced ({', '.join(c['verdicts'])})")  # fmt: skip
    log.info("wrote %s", run_dir / "report.md")
    return out["rows"]


@hydra.main(config_path=CONF_PATH, config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_command(run, cfg)


if __name__ == "__main__":
    entry(main, before=components.load)  # schemas registered before Hydra composes
