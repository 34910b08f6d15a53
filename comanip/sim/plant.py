"""The plant: admittance controller with a scalable gain, the robot's velocity loop, the cart.

    F_h --x G_H--> K / (tau s + 1) --v_ref--> e^{-s T_d} wn^2 / (s^2 + 2 zeta wn s + wn^2) --> v
                                                                              integral --> x

The admittance runs in the robot controller at the control rate and its output v_ref is held
between ticks, so each block is discretized on its own with a zero-order hold (python-control
``c2d``) and the delay is a whole number of ticks. Torch then steps the discrete state-space
models as a batched linear recurrence. The robot force on the cart follows from Newton's law
for the cart: m a = F_h + F_r - friction(v).
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
import torch
from omegaconf import DictConfig


@dataclass(frozen=True)
class DiscreteModel:
    """The discretized blocks, as python-control objects (for tests and inspection)."""

    admittance: control.StateSpace  # u = G_H F_h -> v_ref
    robot: control.StateSpace  # v_ref -> (x, v, a)
    delay_ticks: int
    dt: float

    def series(self) -> control.StateSpace:
        """u -> v of the whole chain, delay included, as one discrete model."""
        delay = control.ss(control.tf([1.0], [1.0] + [0.0] * self.delay_ticks, self.dt))
        robot_v = control.ss(
            self.robot.A, self.robot.B, self.robot.C[1:2], self.robot.D[1:2], self.dt
        )
        return control.series(self.admittance, delay, robot_v)


def discretize(
    K: float, tau: float, wn: float, zeta: float, delay: float, dt: float
) -> DiscreteModel:
    """Build the continuous blocks with python-control and discretize them with a ZOH at dt."""
    admittance = control.ss(control.tf([K], [tau, 1.0]))
    # robot velocity loop with the cart position and acceleration as extra outputs:
    # state (x, v, a); v'' + 2 zeta wn v' + wn^2 v = wn^2 v_ref
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -(wn**2), -2.0 * zeta * wn]])
    B = np.array([[0.0], [0.0], [wn**2]])
    robot = control.ss(A, B, np.eye(3), np.zeros((3, 1)))
    return DiscreteModel(
        admittance=control.c2d(admittance, dt, method="zoh"),
        robot=control.c2d(robot, dt, method="zoh"),
        delay_ticks=int(round(delay / dt)),
        dt=dt,
    )


class Plant:
    """Batched plant: ``step`` advances one tick for ``[B]`` tensors, ``simulate`` whole runs.

    State (a dict of tensors, batch first): ``adm`` [B, 1] admittance state, ``lag`` [B, d]
    the v_ref commands in flight, ``robot`` [B, 3] the (x, v, a) of the cart.
    """

    def __init__(
        self,
        model: DiscreteModel,
        cart_mass: float,
        viscous_friction: float,
        coulomb_friction: float,
        coulomb_eps: float,
        dtype: torch.dtype = torch.float32,
    ):
        self.model = model
        self.dt = model.dt
        self.delay_ticks = model.delay_ticks
        self.cart_mass = cart_mass
        self.viscous_friction = viscous_friction
        self.coulomb_friction = coulomb_friction
        self.coulomb_eps = coulomb_eps
        self.dtype = dtype
        adm, rob = model.admittance, model.robot

        def t(a):
            return torch.as_tensor(np.asarray(a), dtype=dtype)

        # scalars for the first-order admittance: s' = a s + b u, v_ref = c s + d u
        self._adm = tuple(float(np.asarray(m).item()) for m in (adm.A, adm.B, adm.C, adm.D))
        self._rob_At = t(rob.A).T.contiguous()  # row-vector form: state @ A^T
        self._rob_B = t(rob.B).reshape(1, 3)

    # ------------------------------------------------------------------ state
    def initial_state(self, batch: int, x0: torch.Tensor | float = 0.0) -> dict[str, torch.Tensor]:
        robot = torch.zeros(batch, 3, dtype=self.dtype)
        robot[:, 0] = torch.as_tensor(x0, dtype=self.dtype)
        return {
            "adm": torch.zeros(batch, 1, dtype=self.dtype),
            "lag": torch.zeros(batch, max(self.delay_ticks, 1), dtype=self.dtype),
            "robot": robot,
        }

    def reset_state(self, state: dict[str, torch.Tensor], mask: torch.Tensor, x0: float = 0.0):
        """Put the masked batch entries back at rest at x0, in place."""
        for _key, value in state.items():
            value[mask] = 0.0
        state["robot"][mask, 0] = x0

    # ------------------------------------------------------------------ dynamics
    def step(
        self,
        state: dict[str, torch.Tensor],
        F_h: torch.Tensor,
        G_H: torch.Tensor,
        stop: torch.Tensor | None = None,
        v_max: float | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One tick. Returns (x, v, a) of the cart after the tick and puts the new state into
        ``state`` (new tensors, no in-place writes, so gradients can flow through rollouts).

        ``stop`` (bool [B]) commands v_ref = 0 and clears the admittance (the shield's
        velocity stop); ``v_max`` saturates the velocity command (a robot's speed limit)."""
        v_ref = self.admittance(state, G_H * F_h)
        if stop is not None:
            v_ref = self.halt(state, v_ref, stop)
        if v_max is not None:
            v_ref = v_ref.clamp(-v_max, v_max)
        return self.step_robot(state, v_ref)

    def admittance(self, state: dict[str, torch.Tensor], u: torch.Tensor) -> torch.Tensor:
        """The admittance's velocity command for the scaled force ``u = G_H F_h`` (advances
        its state)."""
        a_, b_, c_, d_ = self._adm
        adm = state["adm"]
        state["adm"] = a_ * adm + b_ * u[:, None]
        return c_ * adm[:, 0] + d_ * u

    def halt(self, state: dict[str, torch.Tensor], v_ref: torch.Tensor,
             stop: torch.Tensor) -> torch.Tensor:  # fmt: skip
        """v_ref = 0 and a cleared admittance where ``stop`` (the shield's latch)."""
        state["adm"] = torch.where(stop[:, None], torch.zeros_like(state["adm"]), state["adm"])
        return torch.where(stop, torch.zeros_like(v_ref), v_ref)

    def step_robot(
        self, state: dict[str, torch.Tensor], v_ref: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The robot's velocity loop (with its command delay) for one tick of ``v_ref``."""
        if self.delay_ticks > 0:
            lag = state["lag"]
            v_cmd = lag[:, 0]
            state["lag"] = torch.cat((lag[:, 1:], v_ref[:, None]), 1)
        else:
            v_cmd = v_ref
        robot = state["robot"] @ self._rob_At + v_cmd[:, None] * self._rob_B
        state["robot"] = robot
        return robot[:, 0], robot[:, 1], robot[:, 2]

    def robot_force(self, F_h: torch.Tensor, v: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """F_r the robot applies to the cart: m a = F_h + F_r - (b v + F_c tanh(v / eps))."""
        friction = self.viscous_friction * v + self.coulomb_friction * torch.tanh(
            v / self.coulomb_eps
        )
        return self.cart_mass * a + friction - F_h

    def simulate(
        self, F_h: torch.Tensor, G_H: torch.Tensor | float, x0: float = 0.0
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Open-loop run: ``[B, T]`` force and gain (or a scalar) -> velocity, position ``[B, T]``.

        Sample k of the outputs is the cart after the force of tick k has been applied (the
        output of ``control.forced_response`` at k + 1, i.e. with a one-tick ZOH lag).
        """
        F_h = torch.as_tensor(F_h, dtype=self.dtype)
        if F_h.dim() != 2:
            raise ValueError(f"F_h must be [B, T], got shape {tuple(F_h.shape)}")
        G_H = torch.as_tensor(G_H, dtype=self.dtype).expand_as(F_h)
        state = self.initial_state(F_h.shape[0], x0)
        vs, xs = [], []
        for k in range(F_h.shape[1]):
            x, v, _ = self.step(state, F_h[:, k], G_H[:, k])
            vs.append(v)
            xs.append(x)
        return torch.stack(vs, 1), torch.stack(xs, 1)


def make_plant(cfg: DictConfig, dtype: torch.dtype = torch.float32) -> Plant:
    """The plant for a composed config (uses ``cfg.plant``)."""
    p = cfg.plant if "plant" in cfg else cfg
    model = discretize(p.K, p.tau, p.wn, p.zeta, p.delay, p.dt)
    return Plant(
        model,
        cart_mass=p.cart_mass,
        viscous_friction=p.viscous_friction,
        coulomb_friction=p.coulomb_friction,
        coulomb_eps=p.coulomb_eps,
        dtype=dtype,
    )
