"""Fitts geometry, zone bookkeeping, success and time limit."""

from __future__ import annotations

import pytest
import torch

from comanip.sim.task import Task, fitts_id, zone_width


@pytest.mark.parametrize(("ID", "W"), [(4, 0.02667), (6, 0.00635)])
def test_zone_width_from_id(ID, W):
    assert zone_width(0.40, ID) == pytest.approx(W, rel=1e-3)
    assert fitts_id(0.40, zone_width(0.40, ID)) == pytest.approx(ID)


def run(task, xs, W=0.0267):
    state = task.initial_state(1, torch.tensor([4.0]))
    state["W"][:] = W
    out = []
    for k, x in enumerate(xs):
        out.append(task.update(state, torch.tensor([x]), torch.tensor([k]), torch.tensor([True])))
    return state, out


def test_overshoots_count_reentries():
    task = Task(0.4, hold_time=0.04, time_limit=10.0, dt=0.008)  # hold 5 ticks
    # enter, leave beyond, come back, leave short, come back and stay
    xs = [0.30, 0.40, 0.45, 0.40, 0.35, 0.40, 0.40, 0.40, 0.40, 0.40]
    state, out = run(task, xs)
    assert int(state["overshoots"]) == 2
    assert int(state["t_reach"]) == 1
    assert [bool(s) for s, _ in out] == [False] * 9 + [True]


def test_truncation_at_time_limit():
    task = Task(0.4, hold_time=2.0, time_limit=0.08, dt=0.008)  # 10 ticks
    state, out = run(task, [0.0] * 10)
    assert [bool(t) for _, t in out] == [False] * 9 + [True]
    assert int(state["t_reach"]) == -1


def test_d2t_signed():
    task = Task(0.4, 2.0, 15.0, 0.008)
    assert task.d2t(torch.tensor([0.1, 0.45])).tolist() == pytest.approx([0.3, -0.05])
