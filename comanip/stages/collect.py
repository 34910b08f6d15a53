"""Collect a trial store: the thesis protocol replayed on the synthetic panel, or recorded
trials imported from CSV files (the store format itself is :mod:`comanip.artifacts.store`)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from comanip.artifacts.store import (
    FORMAT,
    DataError,
    check_replaceable,
    import_csv,
    write_store,
)
from comanip.config import CONDITIONS
from comanip.utils import check_writable

SIM_VERSION = "sim-1"  # bump when the simulated people or plant change what a store holds


# --------------------------------------------------------------------------- config hash
def config_hash(cfg: DictConfig) -> str:
    """Hash of everything that decides what a synthetic store holds (the person is always
    the synthetic panel, whatever ``human`` a later stage uses)."""
    parts = {
        k: OmegaConf.to_container(cfg[k], resolve=True)
        for k in ("plant", "task", "panel", "source")
    }
    parts["sim"] = SIM_VERSION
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
    """The config the protocol runs under: the synthetic panel with fixed gains (whatever
    person, agent or intent estimator ``cfg`` has chosen for its own stage)."""
    from comanip.config import (
        FixedAgentConfig,
        IntentConfig,
        ParametricHumanConfig,
        RewardConfig,  # fmt: skip
        derive,
    )

    return derive(
        cfg,
        agent=FixedAgentConfig(gain="nom"),
        intent=IntentConfig(kind="none", window=int(cfg.intent.window)),
        human=ParametricHumanConfig(),
        reward=RewardConfig(scalers="none"),  # a store records no reward
    )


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
    kind = cfg.source.kind
    if kind == "synthetic":
        trials, arrays = collect_synthetic(cfg, progress=progress)
        source, chash = "synthetic", config_hash(cfg)
    elif kind == "csv":
        trials, arrays = import_csv(cfg.source.path, progress=progress,
                                    allow_outside=bool(cfg.source.allow_outside))  # fmt: skip
        source, chash = f"csv:{Path(cfg.source.path).resolve()}", "import"
    else:
        raise DataError(f"source.kind: cannot build a store from '{kind}'")
    return write_store(
        path, trials, arrays, source=source, D=float(cfg.task.D), config_hash=chash,
        overwrite=bool(cfg.data.overwrite) or cfg.data.store == "auto",
    )  # fmt: skip
