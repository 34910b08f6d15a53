"""Train the second layer (ANN + DDQN): ``python -m comanip.train agent=ddqn id=6``.

The command; the work is in :mod:`comanip.stages.train`."""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig

from comanip import CONF_PATH, components
from comanip.utils import entry, run_command

__all__ = ["main", "run"]


def run(cfg: DictConfig, run_dir: Path) -> dict:
    """Train the configured agent; its prerequisites are resolved (built if needed) first."""
    from comanip.stages.resolve import prepare
    from comanip.stages.train import check_budget, require_learning_agent
    from comanip.stages.train import run as train

    require_learning_agent(cfg)
    check_budget(cfg)  # before any prerequisite is built
    return train(prepare(cfg, skip=("agent",)), run_dir)


@hydra.main(config_path=CONF_PATH, config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_command(run, cfg)


if __name__ == "__main__":
    entry(main, before=components.load)  # schemas registered before Hydra composes
