"""Make or import a trial store.

    python -m comanip.collect                                   # the thesis protocol, synthetic
    python -m comanip.collect source=csv source.path=DIR data.store=OUT   # recorded trials
    python -m comanip.collect source=store data.store=OUT export=DIR      # back to CSV files

The store goes to ``data.store`` (default: the artifact cache, keyed by the config). A summary
``collect.json`` goes into the Hydra run dir. Bad input exits with status 2 and writes nothing.
"""

from __future__ import annotations

import collections
import logging
from pathlib import Path
from typing import TYPE_CHECKING

import hydra
from omegaconf import DictConfig

from comanip import CONF_PATH, components
from comanip.config import component, validate
from comanip.utils import entry, run_command, seed_everything, write_json

if TYPE_CHECKING:
    from comanip.artifacts.store import TrialStore

log = logging.getLogger(__name__)


def run(cfg: DictConfig, run_dir: Path | None = None) -> TrialStore:
    from comanip.artifacts.store import TrialStore, export_csv
    from comanip.stages.collect import build_store, store_path

    validate(cfg)
    seed_everything(int(cfg.seed))
    path = store_path(cfg)
    if component(cfg, "source").reads_store:
        store = TrialStore.load(path)
    elif cfg.data.store == "auto" and path.exists():
        log.info("trial store for this config is already in the cache: %s", path)
        store = TrialStore.load(path)
    else:
        store = TrialStore.load(build_store(cfg))
        log.info("wrote trial store %s (%d trials)", store.path, len(store))
    if cfg.export:
        export_csv(store, cfg.export, overwrite=bool(cfg.data.overwrite))
        log.info("exported %d trials as CSV to %s", len(store), cfg.export)
    summary = describe(store)
    print(format_summary(summary))
    if run_dir is not None:
        write_json(Path(run_dir) / "collect.json", summary)
    return store


def describe(store: TrialStore) -> dict:
    def count(key: str) -> dict:
        return dict(sorted(collections.Counter(str(t[key]) for t in store.trials).items()))

    return {
        "store": str(store.path),
        "source": store.manifest["source"],
        "data_hash": store.data_hash,
        "config_hash": store.manifest["config_hash"],
        "trials": len(store),
        "ticks": store.manifest["n_ticks"],
        "per_subject": count("subject_label"),
        "per_condition": count("condition"),
        "per_id": count("id"),
        "sessions": len({t["session"] for t in store.trials}),
        "F_r_missing_trials": store.manifest["flags"]["F_r_missing_trials"],
    }


def format_summary(s: dict) -> str:
    lines = [f"trial store {s['store']}  ({s['source']}, data hash {s['data_hash']})"]
    lines.append(f"  {s['trials']} trials, {s['ticks']} ticks, {s['sessions']} sessions")
    for key in ("per_subject", "per_condition", "per_id"):
        lines.append(f"  {key}: " + ", ".join(f"{k}: {v}" for k, v in s[key].items()))
    if s["F_r_missing_trials"]:
        lines.append(f"  F_r missing (NaN) in {s['F_r_missing_trials']} trials")
    return "\n".join(lines)


@hydra.main(config_path=CONF_PATH, config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_command(run, cfg)


if __name__ == "__main__":
    entry(main, before=components.load)  # schemas registered before Hydra composes
