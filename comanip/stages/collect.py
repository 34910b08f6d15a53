"""Collect a trial store: the thesis protocol replayed on the synthetic panel, or recorded
trials imported from CSV files (the store format itself is :mod:`comanip.artifacts.store`)."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from comanip.agents.policies import FixedAgentConfig
from comanip.artifacts.keys import changed_fields
from comanip.artifacts.store import (
    FORMAT,
    DataError,
    check_replaceable,
    import_csv,
    write_store,
)
from comanip.config import (
    CONDITIONS,
    FITTS_IDS,
    FaultsConfig,
    RewardConfig,
    component,
    derive,
    require,
    schema,
)
from comanip.humans.parametric import ParametricHumanConfig
from comanip.intent.estimator import NoIntentConfig
from comanip.utils import check_writable

Collected = tuple[list[dict], list[dict], str, str]  # trials, arrays, source, config hash
# bump when the simulated people or plant change what a store holds (sim-2: caches still held
# sim-1 stores written by older code, whose trials differ from today's under the same key)
SIM_VERSION = "sim-2"


# --------------------------------------------------------------------------- config hash
def config_hash(cfg: DictConfig) -> str:
    """Hash of everything that decides what a synthetic store holds (the person is always
    the synthetic panel, whatever ``human`` a later stage uses)."""
    parts = {
        k: OmegaConf.to_container(cfg[k], resolve=True)
        for k in ("plant", "task", "panel", "source")
    }
    parts["sim"] = SIM_VERSION
    shield = changed_fields(cfg, "safety")  # the robot's shield, when it is not the default
    if shield:
        parts["safety"] = shield
    text = json.dumps(parts, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def default_store_path(cfg: DictConfig) -> Path:
    return Path(cfg.paths.cache) / "stores" / f"trials-{config_hash(cfg)}"


def store_path(cfg: DictConfig) -> Path:
    return default_store_path(cfg) if cfg.data.store == "auto" else Path(cfg.data.store)


# --------------------------------------------------------------------------- the protocol
def protocol(cfg: DictConfig) -> list[dict]:
    """The thesis protocol: per subject, sessions of randomized trials (same order for all)."""
    src = cfg.source
    cells = [
        (cond, int(fid), rep)
        for cond in src.conditions
        for fid in src.ids
        for rep in range(int(src.reps_per_session))
    ]
    gen = torch.Generator().manual_seed(int(src.seed))
    orders = [torch.randperm(len(cells), generator=gen).tolist() for _ in range(int(src.sessions))]
    trials = []
    for subject in range(int(cfg.panel.n_subjects)):
        for session, order in enumerate(orders):
            for k in order:
                cond, fid, rep = cells[k]
                trials.append(
                    {
                        "subject": subject,
                        "subject_label": str(subject),
                        "id": fid,
                        "condition": cond,
                        "session": session,
                        "rep": session * int(src.reps_per_session) + rep,
                    }
                )
    return trials


def panel_config(cfg: DictConfig) -> DictConfig:
    """The config the protocol runs under: the synthetic panel with fixed gains and clean
    sensors (whatever person, agent, intent estimator or injected faults ``cfg`` has chosen
    for its own stage: a robustness run must not build the store its faults would corrupt)."""
    out = derive(
        cfg,
        agent=FixedAgentConfig(gain="nom"),
        faults=FaultsConfig(),
        intent=NoIntentConfig(window=int(cfg.intent.window)),
        human=ParametricHumanConfig(),
        reward=RewardConfig(scalers="none"),  # a store records no reward
    )
    out.env.compile = False  # the store's key has no env: always the eager tick's stream
    return out


def collect_synthetic(cfg: DictConfig, progress: bool = True) -> tuple[list[dict], list[dict]]:
    """Replay the protocol on the panel, all trials in one batch (so the data does not depend
    on a batch size setting)."""
    from comanip.episodes.rollout import run_episodes

    trials = protocol(cfg)
    gains = {c: float(cfg.plant[f"G_{c}"]) for c in CONDITIONS}
    reset = {
        "subject": torch.tensor([t["subject"] for t in trials]),
        "fitts_id": torch.tensor([float(t["id"]) for t in trials]),
        "G_fixed": torch.tensor([gains[t["condition"]] for t in trials]),
    }
    eps = run_episodes(
        panel_config(cfg), len(trials), seed=int(cfg.source.seed), batch=len(trials), reset=reset,
        progress=progress, desc="collect",
    )  # fmt: skip
    dt = float(cfg.plant.dt)
    arrays = []
    for i in range(eps.count):
        n = int(eps.info["length"][i])
        a = {k: eps.trace(i, k).astype(np.float32) for k in ("x", "v", "F_h", "F_r", "G_H")}
        a["t"] = (np.arange(n) * dt).astype(np.float32)
        arrays.append(a)
    return trials, arrays


def build_store(cfg: DictConfig, progress: bool = True) -> Path:
    """Collect or import per ``cfg.source`` and write the store at ``data.store``."""
    path = store_path(cfg)
    check_replaceable(path, FORMAT, "data.store", "trial store",
                      bool(cfg.data.overwrite) or cfg.data.store == "auto")  # before the work
    check_writable(path.parent)
    trials, arrays, source, chash = component(cfg, "source").build(cfg, progress)
    return write_store(
        path, trials, arrays, source=source, D=float(cfg.task.D), config_hash=chash,
        overwrite=bool(cfg.data.overwrite) or cfg.data.store == "auto",
    )  # fmt: skip


# --------------------------------------------------------------------------- schemas
@schema("source", "synthetic")
@dataclass
class SyntheticSourceConfig:
    """The thesis protocol replayed on the synthetic panel: every subject does ``sessions``
    sessions of conditions x ids x reps_per_session trials, randomized once per session (the
    same order for every subject)."""

    kind: str = "synthetic"
    seed: int = 0  # the protocol's order and the trials' noise (the people: panel.seed)
    sessions: int = 10
    reps_per_session: int = 2
    conditions: list[str] = field(default_factory=lambda: list(CONDITIONS))
    ids: list[int] = field(default_factory=lambda: list(FITTS_IDS))

    def validate(self) -> None:
        require(self.kind == "synthetic", "kind", "must be 'synthetic' for this schema")
        require(self.sessions >= 1, "sessions", "must be >= 1")
        require(self.reps_per_session >= 1, "reps_per_session", "must be >= 1")
        for c in self.conditions:
            require(c in CONDITIONS, "conditions", f"unknown condition '{c}', use {CONDITIONS}")
        for i in self.ids:
            require(i in FITTS_IDS, "ids", f"unknown id {i}, use {FITTS_IDS}")

    reads_store: ClassVar[bool] = False

    def build(self, cfg: DictConfig, progress: bool) -> Collected:
        trials, arrays = collect_synthetic(cfg, progress=progress)
        return trials, arrays, "synthetic", config_hash(cfg)


@schema("source", "csv")
@dataclass
class CsvSourceConfig:
    """Recorded trials: DIR/manifest.csv plus one CSV per trial (layout in the README)."""

    kind: str = "csv"
    path: str = ""
    allow_outside: bool = False  # read manifest entries outside the folder (absolute, ../)

    def validate(self) -> None:
        require(self.kind == "csv", "kind", "must be 'csv' for this schema")
        require(bool(self.path), "path", "give the folder of the recorded trials: source.path=DIR")

    reads_store: ClassVar[bool] = False

    def build(self, cfg: DictConfig, progress: bool) -> Collected:
        trials, arrays = import_csv(self.path, progress=progress, allow_outside=self.allow_outside)
        return trials, arrays, f"csv:{Path(self.path).resolve()}", "import"


@schema("source", "store")
@dataclass
class StoreSourceConfig:
    """An existing trial store (``data.store``), e.g. to export it back to CSV."""

    kind: str = "store"

    def validate(self) -> None:
        require(self.kind == "store", "kind", "must be 'store' for this schema")

    reads_store: ClassVar[bool] = True

    def build(self, cfg: DictConfig, progress: bool) -> Collected:
        raise DataError("source=store reads the existing store at data.store; it builds none")
