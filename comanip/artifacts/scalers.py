"""The reward a config describes, its scalers read from a resolved pareto.json: the chunk or
running scalers for the agent's reward (``reward.accumulate``), the trial scalers for the
evaluation's primary cost."""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

from omegaconf import DictConfig

from comanip.artifacts.checkpoints import resolved
from comanip.artifacts.store import DataError
from comanip.sim.reward import Reward, Scalers

LEVELS = {"chunk": "scalers", "running": "running_scalers", "trial": "trial_scalers"}


@lru_cache(maxsize=16)
def _read(path: str, mtime: float) -> dict:
    try:
        result = json.loads(Path(path).read_text())
        found = {level: Scalers.from_dict(result[key]) for level, key in LEVELS.items()}
        return {**found, "w": float(result["w"])}
    except (ValueError, KeyError, TypeError) as err:
        raise DataError(f"reward.scalers: {path} is not a pareto.json of this version ({err}); "
                        "reward.scalers=auto refits it") from None  # fmt: skip


def make_reward(cfg: DictConfig, level: str | None = None) -> Reward:
    """The reward ``cfg.reward`` describes, with the scalers of ``level`` (chunk, running or
    trial; default ``reward.accumulate``: the agent's); ``reward.scalers`` must be resolved
    (a path). With ``reward.scalers=none`` every level divides by the fixed scales."""
    r = cfg.reward
    accumulate = str(r.accumulate) if level is None else level
    running = accumulate == "running"
    if r.scalers == "none":
        return Reward(float(r.w), None, float(r.effort_scale), float(r.jerk_scale),
                      float(r.time_cost), float(r.unparked_penalty), running)  # fmt: skip
    path = resolved(r.scalers, "reward.scalers")
    if not path.is_file():
        raise DataError(f"reward.scalers: no Pareto analysis at {path}")
    found = _read(str(path), path.stat().st_mtime)
    w = found["w"] if r.w == "auto" else float(r.w)
    return Reward(w, found[accumulate], time_cost=float(r.time_cost),
                  unparked_penalty=float(r.unparked_penalty), running=running)  # fmt: skip
