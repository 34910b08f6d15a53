"""The reward a config describes, its scalers read from a resolved pareto.json."""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

from omegaconf import DictConfig

from comanip.artifacts.checkpoints import resolved
from comanip.artifacts.store import DataError
from comanip.sim.reward import Reward, Scalers


@lru_cache(maxsize=16)
def _read(path: str, mtime: float) -> dict:
    try:
        result = json.loads(Path(path).read_text())
        return {"scalers": Scalers.from_dict(result["scalers"]), "w": float(result["w"])}
    except (ValueError, KeyError, TypeError) as err:
        raise DataError(f"reward.scalers: {path} is not a pareto.json ({err})") from None


def make_reward(cfg: DictConfig) -> Reward:
    """The reward ``cfg.reward`` describes; ``reward.scalers`` must be resolved (a path)."""
    r = cfg.reward
    if r.scalers == "none":
        return Reward(float(r.w), None, float(r.effort_scale), float(r.jerk_scale),
                      float(r.time_cost))  # fmt: skip
    path = resolved(r.scalers, "reward.scalers")
    if not path.is_file():
        raise DataError(f"reward.scalers: no Pareto analysis at {path}")
    found = _read(str(path), path.stat().st_mtime)
    w = found["w"] if r.w == "auto" else float(r.w)
    return Reward(w, found["scalers"], time_cost=float(r.time_cost))
