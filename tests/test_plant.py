"""The torch plant against python-control, steady state, and the robot force."""

from __future__ import annotations

import control
import numpy as np
import pytest
import torch

import comanip
from comanip.sim.plant import discretize


@pytest.fixture(scope="module")
def plant():
    return comanip.make_plant(comanip.compose([]))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matches_control_forced_response(plant, seed):
    gen = torch.Generator().manual_seed(seed)
    T = 600
    F_h = 30.0 * torch.randn(4, T, generator=gen)
    G_H = 0.33 + 2.35 * torch.rand(4, T, generator=gen)
    v, x = plant.simulate(F_h, G_H)
    sys = plant.model.series()
    t = np.arange(T + 1) * plant.dt
    for b in range(4):
        u = np.append((G_H[b] * F_h[b]).double().numpy(), 0.0)
        ref = control.forced_response(sys, T=t, U=u).outputs[1:]  # sample k+1 = after tick k
        err = np.max(np.abs(v[b].double().numpy() - ref)) / np.max(np.abs(ref))
        assert err < 1e-5


def test_position_matches_discretized_integrator(plant):
    gen = torch.Generator().manual_seed(5)
    F_h = 20.0 * torch.randn(2, 400, generator=gen)
    v, x = plant.simulate(F_h, 1.0)
    m = plant.model
    delay = control.tf([1.0], [1.0] + [0.0] * m.delay_ticks, m.dt)
    robot_x = control.ss(m.robot.A, m.robot.B, m.robot.C[0:1], m.robot.D[0:1], m.dt)
    sys = control.series(m.admittance, delay, robot_x)
    for b in range(2):
        u = np.append(F_h[b].double().numpy(), 0.0)
        ref = control.forced_response(sys, T=np.arange(401) * m.dt, U=u).outputs[1:]
        assert np.max(np.abs(x[b].double().numpy() - ref)) <= 1e-5 * np.max(np.abs(ref))


def test_discretization_against_continuous_model():
    """ZOH per block: a smooth input gives the continuous model's response (one-tick lag of
    the sampled admittance and the half-tick of the hold cancel to first order)."""
    m = discretize(0.01, 0.4, 25.0, 0.8, 0.0, 0.008)
    cont = control.series(control.tf([0.01], [0.4, 1.0]), control.tf([625.0], [1.0, 40.0, 625.0]))
    t = np.arange(0, 3.0, 0.008)
    u = 20.0 * np.sin(2 * np.pi * 0.5 * t)
    ref = control.forced_response(cont, T=t, U=u).outputs
    plant = comanip.sim.plant.Plant(m, 26.0, 0.0, 0.0, 0.005, dtype=torch.float64)
    v, _ = plant.simulate(torch.tensor(u)[None], 1.0)
    assert np.max(np.abs(v[0].numpy() - ref)) < 1e-3 * np.max(np.abs(ref))


@pytest.mark.parametrize(("G", "F"), [(0.33, 40.0), (1.0, 10.0), (2.68, -15.0)])
def test_steady_state_velocity(plant, G, F):
    v, x = plant.simulate(torch.full((1, 1500), F), G)
    assert v[0, -1].item() == pytest.approx(G * 0.01 * F, rel=1e-4)
    # the cart integrates the velocity
    assert x[0, -1].item() == pytest.approx(v[0].sum().item() * plant.dt, rel=2e-2)


def test_delay_in_ticks(plant):
    assert plant.delay_ticks == 2  # 16 ms at 125 Hz
    v, _ = plant.simulate(torch.cat([torch.ones(1, 1), torch.zeros(1, 9)], 1) * 100, 1.0)
    # the admittance output reaches the robot two ticks later, the robot needs one more
    assert torch.all(v[0, :2] == 0) and v[0, 3] > 0


def test_robot_force_newton(plant):
    F_h = torch.tensor([10.0, 0.0])
    v = torch.tensor([0.1, 0.0])
    a = torch.tensor([0.0, 1.0])
    F_r = plant.robot_force(F_h, v, a)
    friction = plant.viscous_friction * 0.1 + plant.coulomb_friction * np.tanh(
        0.1 / plant.coulomb_eps
    )
    assert F_r[0].item() == pytest.approx(friction - 10.0, rel=1e-5)
    assert F_r[1].item() == pytest.approx(26.0, rel=1e-5)  # m a at rest


def test_simulate_rejects_bad_shapes(plant):
    with pytest.raises(ValueError, match=r"\[B, T\]"):
        plant.simulate(torch.zeros(5), 1.0)
