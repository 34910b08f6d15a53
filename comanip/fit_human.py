"""Fit the C-VAE person and report its fidelity: ``python -m comanip.fit_human``.

The command; the work is in :mod:`comanip.stages.fit_human`."""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig

from comanip import CONF_PATH, components
from comanip.utils import entry, run_command

__all__ = ["main", "run"]


def run(cfg: DictConfig, run_dir: Path) -> dict:
    """The C-VAE person of this config (fitted into the cache if it is missing) and its
    fidelity report against the training panel and the held-out people."""
    from comanip.config import derive
    from comanip.intent.estimator import switched_on
    from comanip.stages.fit_human import heldout_config, reference_configs, with_cvae
    from comanip.stages.fit_human import run as report
    from comanip.stages.resolve import prepare

    # the estimator too: the report checks the person under the adaptive gains it drives
    cfg = prepare(derive(with_cvae(cfg), intent=switched_on(cfg.intent)), skip=("agent",),
                  store=True)  # fmt: skip
    # the held-out people's own trials; the same estimator, scalers and person as resolved here
    held = prepare(heldout_config(cfg), skip=("human", "agent"), store=True)
    # more panels of the synthetic people (fidelity.reference_panels): their stores only
    others = [prepare(c, skip=("human", "agent"), store=True) for c in reference_configs(cfg)]
    return report(cfg, run_dir, held, others)


@hydra.main(config_path=CONF_PATH, config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_command(run, cfg)


if __name__ == "__main__":
    entry(main, before=components.load)  # schemas registered before Hydra composes
