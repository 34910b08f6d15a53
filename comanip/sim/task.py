"""The Fitts reach-and-park task: geometry, the parking zone, success and time limit, d2t."""

from __future__ import annotations

import math

import torch


def zone_width(D: float, fitts_id: float | torch.Tensor) -> float | torch.Tensor:
    """W from Fitts' index of difficulty (Shannon form): ID = log2(D / W + 1)."""
    if isinstance(fitts_id, torch.Tensor):
        return D / (torch.pow(2.0, fitts_id) - 1.0)
    return D / (2.0**fitts_id - 1.0)


def fitts_id(D: float, W: float) -> float:
    return math.log2(D / W + 1.0)


class Task:
    """Per-episode task bookkeeping for a batch; all state is ``[B]`` tensors in a dict.

    The target is the zone centre at D; the zone is [D - W/2, D + W/2]. Success once the cart
    has stayed in the zone for ``hold_time``; truncation at ``time_limit``.
    """

    def __init__(self, D: float, hold_time: float, time_limit: float, dt: float):
        self.D = D
        self.dt = dt
        self.hold_ticks = int(round(hold_time / dt))
        self.limit_ticks = int(round(time_limit / dt))

    def initial_state(self, batch: int, fitts_id: torch.Tensor) -> dict[str, torch.Tensor]:
        zeros = torch.zeros(batch, dtype=torch.long)
        return {
            "W": zone_width(self.D, fitts_id.float()),
            "hold": zeros.clone(),  # consecutive ticks in the zone
            "in_zone": torch.zeros(batch, dtype=torch.bool),
            "entered": torch.zeros(batch, dtype=torch.bool),  # reached the zone at least once
            "left": torch.zeros(batch, dtype=torch.bool),  # left it after reaching it
            "overshoots": zeros.clone(),  # re-entries after leaving
            "t_reach": torch.full((batch,), -1, dtype=torch.long),  # tick of first entry
        }

    def reset_state(self, state: dict[str, torch.Tensor], mask: torch.Tensor, W: torch.Tensor):
        state["W"][mask] = W
        for key in ("hold", "overshoots"):
            state[key][mask] = 0
        for key in ("in_zone", "entered", "left"):
            state[key][mask] = False
        state["t_reach"][mask] = -1

    def d2t(self, x: torch.Tensor) -> torch.Tensor:
        """Signed distance to the target centre, m (positive before the target)."""
        return self.D - x

    def update(
        self,
        state: dict[str, torch.Tensor],
        x: torch.Tensor,
        tick: torch.Tensor,
        active: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Advance one tick for the active entries; returns (success, truncated) after it."""
        in_zone = (x - self.D).abs() <= 0.5 * state["W"]
        was = state["in_zone"]
        entering = in_zone & ~was & active
        state["overshoots"] += (entering & state["left"]).long()
        first = entering & ~state["entered"]
        state["t_reach"] = torch.where(first, tick, state["t_reach"])
        state["entered"] |= first
        state["left"] |= was & ~in_zone & active
        state["in_zone"] = torch.where(active, in_zone, was)
        state["hold"] = torch.where(active, (state["hold"] + 1) * in_zone.long(), state["hold"])
        success = state["hold"] >= self.hold_ticks
        truncated = (tick + 1 >= self.limit_ticks) & ~success
        return success, truncated
