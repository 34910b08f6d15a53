"""Human intent: K_HII = P(accelerate) - P(decelerate) from the last ticks of (v, F_h).

``intent=none`` is the estimator that knows nothing: K_HII = 0, so the schedule holds G_nom.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase


class NoIntent(TensorDictModuleBase):
    """K_HII = 0 and uniform class probabilities (accelerate, decelerate, no change)."""

    in_keys = ["v"]
    out_keys = ["K_HII", "intent_probs"]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        v = td["v"]
        td["K_HII"] = torch.zeros_like(v)
        td["intent_probs"] = torch.full(v.shape + (3,), 1.0 / 3.0, dtype=v.dtype)
        return td


def make_intent(cfg) -> TensorDictModuleBase:
    if cfg.intent.kind == "none":
        return NoIntent()
    raise ValueError(f"intent.kind: unknown intent estimator '{cfg.intent.kind}'")
