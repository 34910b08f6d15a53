"""Fit the C-VAE person and report its fidelity: ``python -m comanip.fit_human``.

The command; the work is in :mod:`comanip.stages.fit_human`."""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from comanip import CONF_PATH
from comanip.stages.fit_human import run
from comanip.utils import run_command

__all__ = ["main", "run"]


@hydra.main(config_path=CONF_PATH, config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_command(run, cfg)


if __name__ == "__main__":
    main()
