"""The shield under adversarial inputs (hypothesis), and inside the env."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import comanip
from comanip.episodes.rollout import measure, run_episodes
from comanip.sim.safety import make_shield

CFG = comanip.compose([])
P = CFG.plant
DT = float(P.dt)
RATE = float(CFG.safety.rate_limit) * DT  # per tick
PASSIVE = math.exp(-(2.0 / float(P.tau)) * DT)  # G_k / G_{k-1} floor while moving

nasty = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=32),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e6, -1e6, 0.0]),
)
ticks = st.lists(st.tuples(nasty, nasty, nasty), min_size=1, max_size=200)


@settings(max_examples=200, deadline=None)
@given(ticks)
def test_gain_stays_in_bounds_within_rate_and_passive(seq):
    shield = make_shield(CFG)
    state = shield.initial_state(1)
    G_prev = float(P.G_nom)
    for g, F, v in seq:
        G, stop = shield(state, torch.tensor([g]), torch.tensor([F]), torch.tensor([v]))
        G = float(G)
        assert math.isfinite(G)
        assert P.G_min - 1e-6 <= G <= P.G_max + 1e-6
        assert abs(G - G_prev) <= RATE + 1e-5
        moving = not math.isfinite(v) or abs(v) > CFG.safety.v_moving
        if moving:
            assert G_prev * PASSIVE - 1e-5 <= G
        G_prev = G


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=1, max_size=100), st.integers(0, 99))
def test_velocity_breach_latches_a_stop(vs, at):
    shield = make_shield(CFG)
    state = shield.initial_state(1)
    at = min(at, len(vs) - 1)
    vs = list(vs)
    vs[at] = 1.5  # above v_limit = 1 m/s, within the sensor's range
    breached = False
    for k, v in enumerate(vs):
        _, stop = shield(state, torch.tensor([1.0]), torch.tensor([10.0]), torch.tensor([v]))
        breached |= abs(v) > CFG.safety.v_limit
        assert bool(stop) == breached, k
    assert int(state["stops"]) == 1


def test_sensor_fault_holds_then_ramps_to_nominal_and_is_counted():
    shield = make_shield(CFG)
    state = shield.initial_state(1)
    state["G"][:] = 2.0
    Gs = []
    for _ in range(50):
        G, _ = shield(state, torch.tensor([2.6]), torch.tensor([math.nan]), torch.tensor([0.0]))
        Gs.append(float(G))
    assert Gs[0] < 2.0 and all(b <= a for a, b in zip(Gs, Gs[1:], strict=False))
    assert Gs[-1] >= float(P.G_nom)
    assert int(state["faults"]) == 50


def test_fixed_gain_episodes_need_no_intervention_and_shield_off_is_a_noop():
    cfg = comanip.prepare(comanip.compose(["agent=fixed_max", "id=4"]))
    per = measure(cfg, run_episodes(cfg, 6, seed=0))
    assert all(e["shield_clips"] == 0 and e["shield_faults"] == 0 for e in per)
    off = comanip.prepare(comanip.compose(["agent=fixed_max", "id=4", "safety=off"]))
    per_off = measure(off, run_episodes(off, 6, seed=0))
    assert [e["effort"] for e in per] == [e["effort"] for e in per_off]


def test_a_tight_velocity_limit_stops_the_robot_in_the_env():
    cfg = comanip.prepare(comanip.compose(["agent=fixed_max", "id=4", "safety.v_limit=0.1"]))
    eps = run_episodes(cfg, 4, seed=0)
    per = measure(cfg, eps)
    assert all(e["shield_stops"] == 1 for e in per)
    for i in range(eps.count):
        v = eps.trace(i, "v")
        assert abs(v).max() < 0.2  # stopped soon after crossing 0.1 m/s
        assert abs(v[-1]) < 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("agent", ["ann", "ddqn"])
def test_adaptive_controllers_still_park_under_moderate_faults(agent):
    """The trained estimator (and, for ddqn, the agent trained at ID 4 with the grid's default
    person, as experiment=robustness does) from the cache, trained on demand; the moderate
    fault preset on held-out people at ID 4: >= 90 % parked."""
    from comanip.agents.policies import make_policy
    from comanip.evaluation.comparison import artifacts, cell_config, training_config
    from comanip.stages.resolve import resolve_agent_checkpoint

    cfg = comanip.compose(["agent=ddqn", "faults=moderate", f"eval.controllers=[{agent}]",
                           "eval.humans=[heldout]"])  # fmt: skip
    arts = artifacts(cfg)
    cell = cell_config(cfg, arts, agent, "heldout", 4, 1.0, 0)
    if agent == "ddqn":
        cell.agent.checkpoint = str(resolve_agent_checkpoint(training_config(cfg, arts, 4, 0)))
    per = measure(cell, run_episodes(cell, 60, seed=20000, policy=make_policy(cell)))
    assert np.mean([e["success"] for e in per]) >= 0.9
    assert sum(e["shield_faults"] for e in per) == 0  # noise, not out-of-range values
