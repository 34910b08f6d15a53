"""The learned person under adaptive gains against the panel's people, and its recovery."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from tensordict import TensorDict

import comanip
from comanip.agents.policies import RandomPolicy
from comanip.sim.task import zone_width
from comanip.stages import fidelity


def test_compare_checks_each_floor():
    learned = {"F_ave": 12.0, "completion_time": 3.0, "effort": 0.7, "jerk": 1.5, "success": 0.94}
    panel = {"F_ave": 10.0, "completion_time": 3.0, "effort": 1.0, "jerk": 1.0, "success": 0.98}
    row = fidelity.compare(learned, panel)
    assert row["F_ave"]["rel_error"] == pytest.approx(0.2) and row["F_ave"]["within"]
    assert row["effort"]["rel_error"] == pytest.approx(-0.3) and not row["effort"]["within"]
    assert row["jerk"]["rel_error"] == pytest.approx(0.5) and not row["jerk"]["within"]  # 40 %
    assert row["success"]["gap_points"] == pytest.approx(-0.04) and not row["success"]["within"]
    assert not row["all_within"]
    assert fidelity.compare(panel, panel)["all_within"]
    # 97 of 100 episodes against 100 of 100 is 3 points, at the floor (not 3.0000000000000027)
    at_floor = fidelity.compare({**panel, "success": 0.97}, {**panel, "success": 1.0})
    assert at_floor["success"]["within"] and at_floor["all_within"]
    assert not fidelity.compare({**panel, "success": 0.96}, {**panel, "success": 1.0})["all_within"]


def test_random_policy_is_uniform_and_seeded():
    td = TensorDict({"obs": torch.zeros(5000, 4)}, batch_size=[5000])
    a = RandomPolicy(5, seed=3)(td.clone())["action"]
    b = RandomPolicy(5, seed=3)(td.clone())["action"]
    c = RandomPolicy(5, seed=4)(td.clone())["action"]
    assert torch.equal(a, b) and not torch.equal(a, c)
    counts = torch.bincount(a, minlength=5).float() / 5000
    assert torch.all((counts - 0.2).abs() < 0.03)


def test_phase_means_are_each_stretchs_mean_over_the_episodes_still_running():
    class Eps:  # two episodes of 1.5 s and 3 s at dt = 0.5 s: a ramp of the tick's index
        count = 2
        lengths = (3, 6)

        def trace(self, i, key):
            return np.arange(self.lengths[i], dtype=float) * (1 if key == "F_h" else 0)

    out = fidelity.phases(Eps(), dt=0.5)
    # [0, 1) s: ticks 0-1 of both; [1, 2) s: tick 2 of the first, 2-3 of the second;
    # [2, 4) s: ticks 4-5 of the second alone (the first is over)
    assert out["F_h"] == pytest.approx([0.5, (2 + 2.5) / 2, 4.5])
    assert out["G_H"] == pytest.approx([0.0, 0.0, 0.0])


@pytest.mark.parametrize("human", ["parametric", "cvae"])
def test_a_cart_can_start_outside_the_zone(human, human_checkpoint):
    extra = [f"human.checkpoint={human_checkpoint}"] if human == "cvae" else []
    cfg = comanip.compose([f"human={human}", "agent=fixed_nom", "id=6", *extra])
    env = comanip.make_env(cfg, batch_size=3, record=True, seed=1, prepare=True)
    x0 = torch.tensor([0.0, 0.38, 0.42])
    td = env.reset(TensorDict({"x0": x0}, batch_size=[3]))
    assert torch.allclose(td["d2t"], float(cfg.task.D) - x0)
    td = env.step(td.set("action", torch.full((3,), 2)))["next"]
    x = env.trace_arrays()["x"][:, 0]
    assert torch.allclose(x, x0, atol=5e-3)  # one tick from rest
    if human == "cvae":  # the person's window starts at the cart's distance, not at the start
        assert torch.allclose(env.sim["human"]["window"][:, 0, 3], float(cfg.task.D) - x0)


def test_the_report_runs_every_cell_and_draws_its_figure(human_checkpoint, intent_checkpoint,
                                                          tmp_path):  # fmt: skip
    cfg = comanip.prepare(comanip.compose([
        "human=cvae", f"human.checkpoint={human_checkpoint}",
        f"intent.checkpoint={intent_checkpoint}", "intent=ann", "agent=ann",
        "fidelity.adaptive_episodes=2", "fidelity.recovery_episodes=2", "task.time_limit=4",
    ]))  # fmt: skip
    out = fidelity.report(cfg, tmp_path, progress=False)
    json.dumps(out)  # what fit_human writes into fidelity.json
    # 2 panels x 2 IDs x (ANN-only, random multipliers); no agent named
    cells = {(r["panel"], r["id"], r["controller"]) for r in out["cells"]}
    assert cells == {(p, i, c) for p in ("training", "heldout") for i in (4, 6)
                     for c in ("ann", "random")}  # fmt: skip
    assert all(set(fidelity.FLOORS) <= set(r) for r in out["cells"])
    for r in out["cells"]:  # where they part: each signal's mean by stretch, for both
        for who in ("learned", "panel"):
            assert set(r["phases"][who]) == {*fidelity.PHASE_SIGNALS, "overshoot"}
            assert all(len(r["phases"][who][k]) == len(fidelity.PHASES)
                       for k in fidelity.PHASE_SIGNALS)  # fmt: skip
        G = r["phases"]["learned"]["G_H"][0]  # an adaptive gain stays in its range
        assert float(cfg.plant.G_min) <= G <= float(cfg.plant.G_max)
    assert {(r["id"], r["start"]) for r in out["recovery"]} == {
        (i, s) for i in (4, 6) for s in fidelity.RECOVERY_STARTS}
    D = float(cfg.task.D)
    for r in out["recovery"]:
        edge = zone_width(D, r["id"]) / 2
        assert edge < abs(r["x0"] - D) < 2 * edge  # just outside the zone
    assert (tmp_path / "fig_fidelity_adaptive.png").stat().st_size > 0


# --------------------------------------------------------------------------- the default person
@pytest.fixture(scope="module")
def default_person_report():
    """The default learned person (fitted into this test run's cache) checked as fit_human
    checks it."""
    cfg = comanip.prepare(comanip.compose(["human=cvae", "intent=ann", "agent=ann"]))
    return fidelity.report(cfg, progress=False)


@pytest.mark.slow
def test_default_person_within_its_floors_under_adaptive_gains(default_person_report):
    bad = [(r["panel"], r["id"], r["controller"], k) for r in default_person_report["cells"]
           for k in (*fidelity.FLOORS, "success") if not r[k]["within"]]  # fmt: skip
    assert not bad


@pytest.mark.slow
def test_default_person_recovers_from_just_outside_the_zone(default_person_report):
    parked = {(r["id"], r["start"]): r["parked"] for r in default_person_report["recovery"]}
    assert all(p >= fidelity.RECOVERY_MIN for p in parked.values()), parked
    assert np.isfinite(list(parked.values())).all()
