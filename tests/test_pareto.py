"""Reward scalers and the Pareto choice of w."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from comanip.sim.metrics import effort, jerk
from comanip.stages.pareto import Scalers, chunk_measures, pareto_front


def test_pareto_front_by_hand():
    pts = np.array([[0.1, 0.9], [0.2, 0.5], [0.3, 0.6], [0.5, 0.2], [0.6, 0.3], [0.9, 0.1]])
    assert pareto_front(pts).tolist() == [0, 1, 3, 5]


def test_chunks_add_up_to_the_trial_metrics():
    rng = np.random.default_rng(0)
    v = np.cumsum(rng.normal(size=333)) * 1e-3
    F = rng.normal(size=333) * 10
    P, J = chunk_measures(v, F, 0.008, 10.0, 40)
    assert len(P) == 9  # ceil(333 / 40)
    assert P.sum() == pytest.approx(effort(F, v, 0.008))
    assert J.sum() == pytest.approx(jerk(v, 0.008, 10.0))


def test_scalers_land_in_unit_interval_and_agree_in_torch():
    s = Scalers(1.0, 3.0, list(np.linspace(0.0, 10.0, 11) ** 2))
    assert s.effort(np.array([0.0, 2.0, 5.0])).tolist() == [0.0, 0.5, 1.0]
    J = np.array([-1.0, 0.0, 2.5, 49.0, 1e6])
    np.testing.assert_allclose(s.jerk(J), np.interp(J, s.jerk_quantiles, np.linspace(0, 1, 11)))
    t = s.jerk(torch.tensor(J, dtype=torch.float64)).numpy()
    np.testing.assert_allclose(t, s.jerk(J), atol=1e-12)
    assert t.min() == 0.0 and t.max() == 1.0
    assert Scalers.from_dict(s.to_dict()) == s


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    import comanip
    from comanip.collect import run as collect

    out = tmp_path_factory.mktemp("pareto") / "trials"
    return collect(comanip.compose([f"data.store={out}", "source.sessions=2"]))


def test_pareto_command_writes_scalers_front_and_w(store, tmp_path):
    import json

    import comanip
    from comanip.stages.pareto import run

    result = run(comanip.compose([f"data.store={store.path}"]), tmp_path)
    saved = json.loads((tmp_path / "pareto.json").read_text())
    assert saved["w"] == result["w"] and 0.0 <= saved["w"] <= 1.0
    assert (tmp_path / "fig4_6_pareto.png").stat().st_size > 10_000
    assert saved["groups"] == 12  # 6 subjects x 2 IDs
    assert all(0 <= c["on_front"] <= c["winners"] == 12 for c in saved["counts"])
    best = max(c["on_front"] for c in saved["counts"])
    assert saved["winners_on_front"] == best
    pts = np.array(saved["points"])
    assert pts.min() >= 0.0 and pts.max() <= 1.0
    assert (tmp_path / "fig4_6_pareto_trial.png").stat().st_size > 10_000
    chunk, running, trial = (Scalers.from_dict(saved[k]) for k in
                             ("scalers", "running_scalers", "trial_scalers"))  # fmt: skip
    # a trial's running sum ends at its total: the largest running sum is the largest trial's
    assert running.effort_max == pytest.approx(trial.effort_max)
    assert running.jerk_quantiles[-1] == pytest.approx(trial.jerk_quantiles[-1])
    assert trial.effort_max > chunk.effort_max  # a trial holds many chunks
    assert saved["trial"]["groups"] == 12 and 0.0 <= saved["trial"]["w"] <= 1.0
    # the front is non-dominated: no trial beats a front trial on both coordinates
    pos = {t: k for k, t in enumerate(saved["trials"])}
    for t in saved["front"]:
        p = pts[pos[t]]
        assert not np.any((pts[:, 0] < p[0]) & (pts[:, 1] < p[1]))
