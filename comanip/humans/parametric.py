"""People: the synthetic subject panel and its parametric person model (docs/models.md).

The parametric person plans a minimum-jerk reach whose duration follows Fitts' law and shrinks
a little when the robot helps more; tracks the plan through an arm impedance that acts on what
was seen a reaction delay ago; adds the force an imperfect internal model of the admittance
says the plan needs (so a higher gain means less force); adds signal-dependent motor noise and
tremor; corrects with short sub-movements when the cart is not in the zone after the plan ends;
and cannot push harder than a force limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from omegaconf import DictConfig
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase

from comanip.config import PanelConfig, require, schema

SUBJECT_PARAMS = PanelConfig.ranges()


class Panel:
    """Subjects with parameters drawn uniformly from the configured ranges by ``panel.seed``."""

    def __init__(self, panel: DictConfig | PanelConfig):
        gen = torch.Generator().manual_seed(int(panel.seed))
        n = int(panel.n_subjects)
        cols = []
        for name in SUBJECT_PARAMS:
            lo, hi = (float(v) for v in getattr(panel, name))
            cols.append(lo + (hi - lo) * torch.rand(n, generator=gen, dtype=torch.float64))
        self.table = torch.stack(cols, 1).float()  # [n_subjects, n_params]
        self.n_subjects = n
        self.names = SUBJECT_PARAMS

    def params(self, subject: torch.Tensor) -> dict[str, torch.Tensor]:
        rows = self.table[subject.long()]
        return {name: rows[:, i] for i, name in enumerate(self.names)}

    def describe(self) -> list[dict[str, float]]:
        return [
            {name: round(float(v), 4) for name, v in zip(self.names, row, strict=True)}
            for row in self.table
        ]


def min_jerk(s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Normalized minimum-jerk profile at phase s in [0, 1]: position, d/ds, d2/ds2."""
    s = s.clamp(0.0, 1.0)
    s2 = s * s
    pos = s2 * s * (10.0 - 15.0 * s + 6.0 * s2)
    vel = s2 * (30.0 - 60.0 * s + 30.0 * s2)
    acc = s * (60.0 - 180.0 * s + 120.0 * s2)
    return pos, vel, acc


class ParametricHuman(TensorDictModuleBase):
    """Human force for a whole batch, one tick per call.

    Reads ``x``, ``v`` (the cart after the last tick), ``G_H`` (the gain now), ``tick`` and the
    person's own state under ``"human"``; writes ``F_h`` and updates that state in place.
    """

    in_keys = ["x", "v", "G_H", "tick", "human"]
    out_keys = ["F_h", "human"]
    noise_dims = 3  # normal draws a tick: motor noise (2), a corrective sub-movement's aim

    def __init__(
        self,
        panel: Panel,
        D: float,
        dt: float,
        K: float,
        tau: float,
        G_nom: float,
        noise_cutoff: float,
        max_delay: float = 0.3,
    ):
        super().__init__()
        self.panel = panel
        self.n_subjects = int(panel.n_subjects)  # comanip.humans.base.Person
        self.D, self.dt, self.K, self.tau, self.G_nom = D, dt, K, tau, G_nom
        self.hist_len = int(math.ceil(max_delay / dt)) + 1
        wc = 2.0 * math.pi * noise_cutoff
        self.noise_alpha = dt * wc / (1.0 + dt * wc)
        # white input scaled so the low-passed noise has the configured standard deviation
        self.noise_gain = math.sqrt((2.0 - self.noise_alpha) / self.noise_alpha)
        self.dwell = 0.15  # s after a sub-movement ends before the person judges the result
        self.correction_aim = 0.2  # sd of a correction's end point, fraction of W
        self.settle_speed = 0.03  # m/s: a correction starts once the cart is seen nearly still
        self.min_rate = 0.25  # the plan never waits slower than a quarter of its pace

    # ------------------------------------------------------------------ episodes
    def initial_state(self, batch: int) -> TensorDict:
        z = torch.zeros(batch)
        return TensorDict(
            {
                "params": torch.zeros(batch, len(SUBJECT_PARAMS)),  # columns: SUBJECT_PARAMS
                "delay": torch.ones(batch, dtype=torch.long),
                "hist_x": torch.zeros(batch, self.hist_len),
                "hist_v": torch.zeros(batch, self.hist_len),
                "plan_s": z.clone(),  # phase of the current sub-movement, 0 -> 1
                "plan_idle": z.clone(),  # s since it ended
                "F_cmd": z.clone(),  # force the person meant to apply, before noise and limit
                "plan_x0": z.clone(),
                "plan_dx": z.clone(),
                "plan_T": torch.ones(batch),
                "G_hat": torch.full((batch,), self.G_nom),
                "noise": z.clone(),
                "phase": z.clone(),
                "W": torch.full((batch,), 0.01),
            },
            batch_size=[batch],
        )

    def reset(
        self,
        state: TensorDictBase,
        mask: torch.Tensor,
        subject: torch.Tensor,
        fitts_id: torch.Tensor,
        G_H0: torch.Tensor,
        gen: torch.Generator,
        x0: torch.Tensor,
    ) -> None:
        """Start new episodes for the masked entries: subject, plan (from the cart's start
        ``x0`` to an aim point near the target), noise phase."""
        n = int(mask.sum())
        if n == 0:
            return
        p = self.panel.params(subject)
        state["params"][mask] = self.panel.table[subject.long()]
        G_hat = p["gain_bias"] * G_H0
        T = (p["fitts_a"] + p["fitts_b"] * fitts_id) * (self.G_nom / G_hat) ** p["speed_gain_exp"]
        aim = self.D * (1.0 + p["aim_error"] * torch.randn(n, generator=gen))
        state["delay"][mask] = (
            torch.round(p["reaction_delay"] / self.dt).long().clamp(1, self.hist_len - 1)
        )
        state["hist_x"][mask] = x0[:, None]
        state["hist_v"][mask] = 0.0
        state["plan_s"][mask] = 0.0
        state["plan_idle"][mask] = 0.0
        state["F_cmd"][mask] = 0.0
        state["plan_x0"][mask] = x0
        state["plan_dx"][mask] = aim - x0
        state["plan_T"][mask] = T
        state["G_hat"][mask] = G_H0
        state["noise"][mask] = 0.0
        state["phase"][mask] = 2.0 * math.pi * torch.rand(n, generator=gen)
        state["W"][mask] = self.D / (2.0**fitts_id - 1.0)

    # ------------------------------------------------------------------ one tick
    def forward(self, td: TensorDictBase, gen: torch.Generator | None = None,
                noise: torch.Tensor | None = None) -> TensorDictBase:  # fmt: skip
        """``noise``: this tick's ``[noise_dims, N]`` normal draws, made by the env before it
        (a compiled tick); None: drawn here from ``gen``."""
        s = td["human"]
        p = dict(zip(SUBJECT_PARAMS, s["params"].unbind(1), strict=True))
        x_d, v_d = self._seen(s, td["x"], td["v"], td["tick"])
        G_i = self._perceived_gain(s, p, td["G_H"])
        aim = None if noise is None else noise[2]
        x_p, v_p, a_p = self._plan(s, p, x_d, v_d, gen, aim)
        # impedance on the delayed error, scaled down (partly) when the robot helps more
        scale = (self.G_nom / G_i) ** p["compensation"]
        F_fb = scale * (p["stiffness"] * (x_p - x_d) + p["damping"] * (v_p - v_d))
        # feed-forward: the inverse of the admittance as the person believes it to be
        F_ff = p["ff_accuracy"] * (v_p + self.tau * a_p) / (G_i * self.K)
        F_cmd = F_fb + F_ff
        s["F_cmd"] = F_cmd
        white = None if noise is None else noise[:2]
        F = F_cmd + self._motor_noise(s, p, F_cmd, gen, white) + self._tremor(s, p, td["tick"])
        limit = p["force_limit"]
        td["F_h"] = F.clamp(-limit, limit)
        return td

    def _seen(self, s: TensorDictBase, x, v, tick) -> tuple[torch.Tensor, torch.Tensor]:
        """The cart as the person sees it: a reaction delay ago (a ring buffer by tick)."""
        ptr = (tick % self.hist_len)[:, None]
        s["hist_x"].scatter_(1, ptr, x[:, None])
        s["hist_v"].scatter_(1, ptr, v[:, None])
        idx = (tick - s["delay"]).remainder(self.hist_len)[:, None]
        return s["hist_x"].gather(1, idx)[:, 0], s["hist_v"].gather(1, idx)[:, 0]

    def _perceived_gain(self, s: TensorDictBase, p: dict, G_H: torch.Tensor) -> torch.Tensor:
        """The gain as the person perceives it: lagged and biased."""
        G_hat = s["G_hat"] + (self.dt / p["gain_perception_tau"]) * (G_H - s["G_hat"])
        s["G_hat"] = G_hat
        return (p["gain_bias"] * G_hat).clamp_min(1e-3)

    def _plan(self, s: TensorDictBase, p: dict, x_d, v_d, gen,
              aim_noise: torch.Tensor | None = None) -> tuple[torch.Tensor, ...]:  # fmt: skip
        """The minimum-jerk sub-movement's position, velocity and acceleration now.

        The plan advances in its own phase: when it asks for more force than the person can
        give, it slows down (by the ratio of the two, last tick's). Once a sub-movement has
        ended and the cart is seen nearly still outside the zone, a corrective one starts
        towards the zone centre. With ``aim_noise`` given (a compiled tick) that branch is taken
        for every episode and selected per episode: no data-dependent ``if``, one graph."""
        dt, T, dx = self.dt, s["plan_T"], s["plan_dx"]
        rate = (p["force_limit"] / s["F_cmd"].abs().clamp_min(1e-6)).clamp(self.min_rate, 1.0) / T
        phase = s["plan_s"] + rate * dt
        idle = s["plan_idle"] + dt * (phase >= 1.0).float()
        outside = (x_d - self.D).abs() > 0.4 * s["W"]
        redo = (idle > self.dwell) & outside & (v_d.abs() < self.settle_speed)
        if aim_noise is not None or bool(redo.any()):
            if aim_noise is None:
                aim_noise = torch.randn(x_d.shape, generator=gen)
            aim = self.D + self.correction_aim * s["W"] * aim_noise
            s["plan_x0"] = torch.where(redo, x_d, s["plan_x0"])
            dx = torch.where(redo, aim - x_d, dx)
            s["plan_dx"] = dx
            T = torch.where(redo, p["correction_time"], T)
            s["plan_T"] = T
            rate = torch.where(redo, 1.0 / T, rate)
            phase = torch.where(redo, 0.0, phase)
            idle = torch.where(redo, 0.0, idle)
        s["plan_s"] = phase
        s["plan_idle"] = idle
        pos, vel, acc = min_jerk(phase)
        return s["plan_x0"] + dx * pos, dx * vel * rate, dx * acc * rate * rate

    def _motor_noise(self, s: TensorDictBase, p: dict, F_cmd: torch.Tensor, gen,
                     white: torch.Tensor | None = None) -> torch.Tensor:  # fmt: skip
        """Signal-dependent motor noise plus a floor, low-passed."""
        if white is None:
            white = torch.randn((2,) + F_cmd.shape, generator=gen)
        drive = self.noise_gain * (
            p["noise_sd"] * F_cmd.abs() * white[0] + p["noise_floor"] * white[1]
        )
        s["noise"] = s["noise"] + self.noise_alpha * (drive - s["noise"])
        return s["noise"]

    def _tremor(self, s: TensorDictBase, p: dict, tick: torch.Tensor) -> torch.Tensor:
        t = tick.float() * self.dt
        return p["tremor_amp"] * torch.sin(2.0 * math.pi * p["tremor_freq"] * t + s["phase"])


# --------------------------------------------------------------------------- schema
@schema("human", "parametric")
@dataclass
class ParametricHumanConfig:
    """The synthetic person (docs/models.md); its parameters come from ``panel``."""

    kind: str = "parametric"

    def validate(self) -> None:
        require(self.kind == "parametric", "kind", "must be 'parametric' for this schema")

    def build(self, cfg: DictConfig, dt: float) -> ParametricHuman:
        return ParametricHuman(Panel(cfg.panel), D=cfg.task.D, dt=dt, K=cfg.plant.K,
                               tau=cfg.plant.tau, G_nom=cfg.plant.G_nom,
                               noise_cutoff=cfg.panel.noise_cutoff)  # fmt: skip
