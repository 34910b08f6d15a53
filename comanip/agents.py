"""Agents: the controllers that pick the multiplier of K_HII every decision.

Fixed-gain and ANN-only controllers have no trainable parameters; they always choose the
multiplier 1 (the fixed ones also pin G_H in the env, see :func:`comanip.env.fixed_gain`), so
they run through the same env, trainer and evaluator as a learned agent.
"""

from __future__ import annotations

import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase


class ConstantPolicy(TensorDictModuleBase):
    """Always the same action index."""

    in_keys = ["obs"]
    out_keys = ["action"]

    def __init__(self, index: int):
        super().__init__()
        self.index = index

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        td["action"] = torch.full(td.batch_size, self.index, dtype=torch.long)
        return td


def controller_name(cfg: DictConfig) -> str:
    """The name rows and figures use: fixed_min | fixed_nom | fixed_max | ann | ddqn."""
    if cfg.agent.kind == "fixed":
        return f"fixed_{cfg.agent.gain}"
    return str(cfg.agent.kind)


def make_policy(cfg: DictConfig) -> TensorDictModuleBase:
    multipliers = list(cfg.env.multipliers)
    if cfg.agent.kind in ("fixed", "ann"):
        return ConstantPolicy(multipliers.index(1.0))
    raise ValueError(f"agent.kind: unknown agent '{cfg.agent.kind}'")
