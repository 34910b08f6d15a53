"""Gather a sweep into one table and figure: ``python -m comanip.report sweep_dir=DIR``.

The command; the work is in :mod:`comanip.reporting.sweep`."""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from comanip import CONF_PATH, components
from comanip.reporting.sweep import run
from comanip.utils import entry, run_command

components.load()  # every schema registered before Hydra composes

__all__ = ["main", "run"]


@hydra.main(config_path=CONF_PATH, config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_command(run, cfg)


if __name__ == "__main__":
    entry(main)
