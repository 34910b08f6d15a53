"""The adaptive gain schedule (docs/models.md; after Hamad et al. 2021).

    I_k   = clip(I_{k-1} + c a_k K_HII,k dt, -I_lim, I_lim)
    G_H,k = G_min + (G_max - G_min) sigmoid(alpha I_k + beta)

with beta = logit((G_nom - G_min) / (G_max - G_min)), so that I = 0 gives G_nom. a_k is the
agent's multiplier (1 for ANN-only). A fixed-gain controller pins G_H instead (``G_fixed``
finite); NaN in ``G_fixed`` means "adaptive".
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase


class GainSchedule(TensorDictModuleBase):
    in_keys = ["K_HII", "multiplier", "G_fixed", "I"]
    out_keys = ["G_H", "I"]

    def __init__(
        self,
        G_min: float,
        G_nom: float,
        G_max: float,
        c: float,
        alpha: float,
        I_lim: float,
        dt: float,
    ):
        super().__init__()
        if not G_min < G_nom < G_max:
            raise ValueError(f"needs G_min < G_nom < G_max, got {G_min}, {G_nom}, {G_max}")
        self.G_min, self.G_nom, self.G_max = G_min, G_nom, G_max
        self.c, self.alpha, self.I_lim, self.dt = c, alpha, I_lim, dt
        r = (G_nom - G_min) / (G_max - G_min)
        self.beta = math.log(r / (1.0 - r))

    def gain(self, I: torch.Tensor) -> torch.Tensor:
        s = torch.sigmoid(I * self.alpha + self.beta)
        return s.mul_(self.G_max - self.G_min).add_(self.G_min)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        # a bad K_HII (NaN, out of [-1, 1]) must never push the gain: treat NaN as 0, clip
        K = torch.nan_to_num(td["K_HII"], nan=0.0, posinf=1.0, neginf=-1.0).clamp_(-1.0, 1.0)
        I = torch.addcmul(td["I"], td["multiplier"], K, value=self.c * self.dt)
        I = I.clamp_(-self.I_lim, self.I_lim)
        td["I"] = I
        G_fixed = td["G_fixed"]
        td["G_H"] = torch.where(G_fixed.isnan(), self.gain(I), G_fixed)
        return td


def make_schedule(cfg) -> GainSchedule:
    p, s = cfg.plant, cfg.schedule
    return GainSchedule(p.G_min, p.G_nom, p.G_max, s.c, s.alpha, s.I_lim, p.dt)
