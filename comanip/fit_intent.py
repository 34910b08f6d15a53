"""Fit the intent estimator: ``python -m comanip.fit_intent [split=trials|subject]``.

The command; the work is in :mod:`comanip.stages.fit_intent`."""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig

from comanip import CONF_PATH, components
from comanip.utils import entry, run_command

__all__ = ["main", "run"]


def run(cfg: DictConfig, run_dir: Path) -> dict:
    """Fit on the config's store (collected first if needed) and report."""
    from comanip.stages.fit_intent import run as fit
    from comanip.stages.resolve import prepare

    return fit(prepare(cfg, skip=("intent", "human", "agent"), store=True), run_dir)


@hydra.main(config_path=CONF_PATH, config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_command(run, cfg)


if __name__ == "__main__":
    entry(main, before=components.load)  # schemas registered before Hydra composes
