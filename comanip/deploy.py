"""Run a controller in a hard 125 Hz loop: ``python -m comanip.deploy robot=sim`` (the

The command; the work is in :mod:`comanip.robot.loop`."""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig

from comanip import CONF_PATH, components
from comanip.utils import entry, run_command

__all__ = ["main", "run"]


def run(cfg: DictConfig, run_dir: Path):
    from comanip.robot.loop import run as work

    return work(cfg, run_dir)


@hydra.main(config_path=CONF_PATH, config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_command(run, cfg)


if __name__ == "__main__":
    entry(main, before=components.load)  # schemas registered before Hydra composes
