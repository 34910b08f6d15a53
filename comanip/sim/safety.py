"""The safety shield between every controller and the plant (simulation and run time alike).

Each tick the controller proposes a gain ``G_des``; the shield applies

1. sensor check: a non-finite or out-of-range force or velocity is a *fault*: the gain holds
   the last safe value and ramps towards ``G_nom`` at ``fault_ramp`` per second; a fault that
   lasts longer than ``max_fault_time`` latches a stop;
2. bounds: ``G`` clipped to ``[G_min, G_max]`` (a non-finite ``G_des`` holds the last gain);
3. rate: ``|dG/dt| <= rate_limit``;
4. passivity: the admittance ``m v' + b v = G F_h`` (ours: ``m = tau / K``, ``b = 1 / K``)
   stores ``E = m v^2 / (2 G)``; with ``dE/dt = F_h v - b v^2 / G - m v^2 G' / (2 G^2)`` the port
   is passive (``dE/dt <= F_h v``) iff ``G' >= -(2 b / m) G = -(2 / tau) G``. While the cart
   moves, a decrease is therefore limited to ``G_k >= G_{k-1} exp(-(2 / tau) dt / relax)``
   (``passivity_relax`` > 1 loosens it; ``passivity=false`` drops it);
5. velocity limit: ``|v| > v_limit`` latches a stop (the robot's ``v_ref = 0``) for the rest
   of the episode.

Two guards sit on the actuator side and hold even with the shield switched off (they only
replace what would otherwise be NaN or infinite):

- :meth:`Shield.admit`: the force entering the admittance is the held last good sample when
  the new one is non-finite or beyond ``force_range``; a finite force beyond the range (a
  broken sensor or a collision, no person pushes that hard) latches a stop;
- :meth:`Shield.command`: a non-finite velocity command, or one above ``v_limit``, latches a
  stop; after a stop the command is 0.

Every intervention is counted per episode: ``clips`` (the applied gain differs from the
proposed one), ``faults`` (ticks with a bad sensor value), ``stops`` (latches), and the first
latch's cause is kept in ``reason`` (an index into :data:`STOP_REASONS`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from tensordict import TensorDict

STOP_REASONS = ("", "velocity limit", "force out of range", "sensor fault", "command limit")
VELOCITY, FORCE, SENSOR, COMMAND = 1, 2, 3, 4


@dataclass
class ShieldLimits:
    G_min: float
    G_nom: float
    G_max: float
    dt: float
    rate_limit: float  # 1/s
    passivity_rate: float  # 1/s: 2 b / m of the admittance, divided by the relax factor
    v_moving: float  # m/s: the passivity bound holds above this speed
    v_limit: float  # m/s: stop above this speed (sensed or commanded)
    force_range: float  # N: |F_h| beyond it is a sensor fault, and stops the robot
    velocity_range: float  # m/s: |v| beyond it is a sensor fault
    fault_ramp: float  # 1/s towards G_nom during a fault
    max_fault_ticks: int = 25  # consecutive faulty ticks before a stop latches
    enabled: bool = True


class Shield:
    """Batched and stateless apart from ``state`` (a TensorDict the caller keeps)."""

    def __init__(self, limits: ShieldLimits):
        self.limits = limits

    def initial_state(self, batch: int) -> TensorDict:
        long = torch.zeros(batch, dtype=torch.long)
        return TensorDict(
            {
                "G": torch.full((batch,), self.limits.G_nom),
                "stop": torch.zeros(batch, dtype=torch.bool),
                "fault": torch.zeros(batch, dtype=torch.bool),
                "clips": long.clone(), "faults": long.clone(), "stops": long.clone(),
                "reason": long.clone(), "fault_run": long.clone(),
                "F_adm": torch.zeros(batch),  # the last good force that entered the admittance
            },
            batch_size=[batch],
        )  # fmt: skip

    def reset(self, state: TensorDict, mask: torch.Tensor, G0: torch.Tensor) -> None:
        state["G"][mask] = G0
        for key in ("stop", "fault"):
            state[key][mask] = False
        for key in ("clips", "faults", "stops", "reason", "fault_run", "F_adm"):
            state[key][mask] = 0

    def _latch(self, state: TensorDict, breach: torch.Tensor, reason: int) -> None:
        new = breach & ~state["stop"]
        state["stops"] += new
        state["reason"] = torch.where(new, reason, state["reason"])
        state["stop"] = state["stop"] | breach

    def __call__(self, state: TensorDict, G_des: torch.Tensor, F_h: torch.Tensor,
                 v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:  # fmt: skip
        """The applied gain and the stop flag for this tick, from the proposed gain and the
        sensed force and velocity (updates ``state``)."""
        L = self.limits
        if not L.enabled:
            return G_des, state["stop"]
        G_prev = state["G"]
        v_abs = v.abs()
        ok = (F_h.abs() <= L.force_range) & (v_abs <= L.velocity_range)  # NaN and inf fail
        fault = ~ok
        step = L.fault_ramp * L.dt
        toward_nom = G_prev + (L.G_nom - G_prev).clamp(-step, step)
        finite = torch.isfinite(G_des)
        wanted = torch.where(finite, G_des, G_prev)
        G = torch.where(fault, toward_nom, wanted).clamp(L.G_min, L.G_max)
        G = G.clamp(G_prev - L.rate_limit * L.dt, G_prev + L.rate_limit * L.dt)
        if L.passivity_rate > 0:
            moving = fault | (v_abs > L.v_moving)  # a faulty speed is unknown: moving
            floor = G_prev * math.exp(-L.passivity_rate * L.dt)
            G = torch.where(moving, torch.maximum(G, floor), G)
        self._latch(state, ok & (v_abs > L.v_limit), VELOCITY)
        state["fault_run"] = torch.where(fault, state["fault_run"] + 1, 0)
        self._latch(state, state["fault_run"] > L.max_fault_ticks, SENSOR)
        state["clips"] += (ok & ((G - G_des).abs() > 1e-6)) | ~finite
        state["faults"] += fault
        state["fault"] = fault
        state["G"] = G
        return G, state["stop"]

    def admit(self, state: TensorDict, F_h: torch.Tensor) -> torch.Tensor:
        """The force that may enter the admittance this tick (see the module docstring)."""
        L = self.limits
        F_abs = F_h.abs()
        F = torch.where(F_abs <= L.force_range, F_h, state["F_adm"])  # else the last good one
        state["F_adm"] = F
        if L.enabled:  # finite but beyond the range
            self._latch(state, (F_abs > L.force_range) & (F_abs < math.inf), FORCE)
        return F

    def command(self, state: TensorDict, v_ref: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A velocity command that is finite, within ``v_limit`` and 0 after a stop, and the
        stop flag (a command that breaks the limit latches it)."""
        bad = ~torch.isfinite(v_ref)
        breach = bad
        if self.limits.enabled:  # with the shield off only non-finite commands stop
            breach = ~(v_ref.abs() <= self.limits.v_limit)  # NaN and inf compare False
        self._latch(state, breach, COMMAND)
        stop = state["stop"]
        return torch.where(stop | bad, 0.0, v_ref), stop


def stop_reason(state: TensorDict, i: int = 0) -> str:
    """Why entry ``i`` stopped ('' if it did not)."""
    return STOP_REASONS[int(state["reason"][i])]


def make_shield(cfg) -> Shield:
    p, s = cfg.plant, cfg.safety
    relax = float(s.passivity_relax)
    rate = (2.0 / float(p.tau)) / relax if bool(s.passivity) else 0.0
    return Shield(ShieldLimits(
        G_min=float(p.G_min), G_nom=float(p.G_nom), G_max=float(p.G_max), dt=float(p.dt),
        rate_limit=float(s.rate_limit), passivity_rate=rate, v_moving=float(s.v_moving),
        v_limit=float(s.v_limit), force_range=float(s.force_range),
        velocity_range=float(s.velocity_range), fault_ramp=float(s.fault_ramp),
        max_fault_ticks=max_fault_ticks(cfg), enabled=bool(s.enabled),
    ))  # fmt: skip


def max_fault_ticks(cfg) -> int:
    return int(round(float(cfg.safety.max_fault_time) / float(cfg.plant.dt)))
