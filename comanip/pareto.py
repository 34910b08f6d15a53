"""Reward scalers and the weight w from a Pareto analysis (thesis sections 2.3, 4.2.2; Fig. 4.6).

The command; the work is in :mod:`comanip.stages.pareto`."""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig

from comanip import CONF_PATH, components
from comanip.utils import entry, run_command

__all__ = ["main", "run"]


def run(cfg: DictConfig, run_dir: Path) -> dict:
    """The analysis of the config's store (collected first if needed)."""
    from comanip.stages.pareto import run as analyse
    from comanip.stages.resolve import prepare

    return analyse(prepare(cfg, skip=("scalers", "intent", "human", "agent"), store=True), run_dir)


@hydra.main(config_path=CONF_PATH, config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_command(run, cfg)


if __name__ == "__main__":
    entry(main, before=components.load)  # schemas registered before Hydra composes
