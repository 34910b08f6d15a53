"""Analyze a trial store: ``python -m comanip.analyze [data.store=PATH]``.

Writes the Fig. 4.1, 4.2, 4.5 and Fitts figures, ``summary.md`` and ``analysis.json`` into the
Hydra run dir. Without ``data.store`` it takes the default synthetic store from the cache
(collecting it first if it is not there yet).
"""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
from omegaconf import DictConfig

from comanip import CONF_PATH, components
from comanip.config import validate
from comanip.utils import atomic_write, entry, run_command, seed_everything, write_json

log = logging.getLogger(__name__)


def run(cfg: DictConfig, run_dir: Path) -> dict:
    from comanip.reporting.analysis import analyze_store, summary_markdown
    from comanip.stages.resolve import resolve_store

    validate(cfg)
    seed_everything(int(cfg.seed))
    store = resolve_store(cfg, say=log.info)
    result = analyze_store(store, cfg, Path(run_dir))
    write_json(Path(run_dir) / "analysis.json", result)
    text = summary_markdown(result)
    atomic_write(Path(run_dir) / "summary.md", lambda p: p.write_text(text + "\n"))
    print(text.split("## Figures")[0].rstrip())
    log.info("wrote %s", Path(run_dir) / "summary.md")
    return result


@hydra.main(config_path=CONF_PATH, config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_command(run, cfg)


if __name__ == "__main__":
    entry(main, before=components.load)  # schemas registered before Hydra composes
