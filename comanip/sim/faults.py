"""Fault injection on what the controller senses (the person always feels the true cart).

Per tick the true force and velocity go through, in this order:

    delay (``delay`` ticks)  ->  + bias (force, drawn once per episode, sd ``force_bias``)
    + Gaussian noise (sd ``force_noise``, ``velocity_noise``)  ->  dropped samples hold the
    last sensed value (probability ``drop``; the first tick of an episode always arrives)

``level`` scales every magnitude (noise, bias, drop probability, delay) so one preset gives a
sweep; the robot's velocity saturation (``v_saturation``, 0 = off) acts on the plant.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict


@dataclass
class FaultLevels:
    force_noise: float = 0.0  # N
    force_bias: float = 0.0  # N, sd of the per-episode bias
    delay: int = 0  # ticks
    drop: float = 0.0  # probability a sample is lost (held at the last value)
    velocity_noise: float = 0.0  # m/s
    v_saturation: float = 0.0  # m/s, the robot's speed limit; 0 = none

    @property
    def active(self) -> bool:
        return any((self.force_noise, self.force_bias, self.delay, self.drop,
                    self.velocity_noise))  # fmt: skip


class Faults:
    """Batched sensor faults; the caller keeps ``state`` and passes a generator."""

    def __init__(self, levels: FaultLevels):
        self.levels = levels

    def initial_state(self, batch: int) -> TensorDict:
        k = int(self.levels.delay) + 1
        return TensorDict(
            {
                "F_buf": torch.zeros(batch, k), "v_buf": torch.zeros(batch, k),
                "bias": torch.zeros(batch), "F": torch.zeros(batch), "v": torch.zeros(batch),
                "started": torch.zeros(batch, dtype=torch.bool),
            },
            batch_size=[batch],
        )  # fmt: skip

    def reset(self, state: TensorDict, mask: torch.Tensor, gen: torch.Generator | None) -> None:
        m = int(mask.sum())
        if not m:
            return
        for key in ("F_buf", "v_buf", "F", "v"):
            state[key][mask] = 0.0
        state["started"][mask] = False
        if self.levels.force_bias > 0:
            state["bias"][mask] = torch.randn(m, generator=gen) * self.levels.force_bias
        else:
            state["bias"][mask] = 0.0

    def __call__(self, state: TensorDict, F_h: torch.Tensor, v: torch.Tensor,
                 gen: torch.Generator | None) -> tuple[torch.Tensor, torch.Tensor]:  # fmt: skip
        """(sensed force, sensed velocity) for this tick's true values."""
        L = self.levels
        if not L.active:
            return F_h, v
        state["F_buf"] = torch.cat((state["F_buf"][:, 1:], F_h[:, None]), 1)
        state["v_buf"] = torch.cat((state["v_buf"][:, 1:], v[:, None]), 1)
        F = state["F_buf"][:, 0] + state["bias"]
        w = state["v_buf"][:, 0]
        n = len(F_h)
        if L.force_noise > 0:
            F = F + torch.randn(n, generator=gen) * L.force_noise
        if L.velocity_noise > 0:
            w = w + torch.randn(n, generator=gen) * L.velocity_noise
        if L.drop > 0:
            lost = (torch.rand(n, generator=gen) < L.drop) & state["started"]
            F = torch.where(lost, state["F"], F)
            w = torch.where(lost, state["v"], w)
        state["started"] = torch.ones_like(state["started"])
        state["F"], state["v"] = F, w
        return F, w


def make_faults(cfg) -> Faults:
    f = cfg.faults
    s = float(f.level)
    return Faults(FaultLevels(
        force_noise=float(f.force_noise) * s, force_bias=float(f.force_bias) * s,
        delay=int(round(int(f.delay) * s)), drop=min(1.0, float(f.drop) * s),
        velocity_noise=float(f.velocity_noise) * s, v_saturation=float(f.v_saturation),
    ))  # fmt: skip
