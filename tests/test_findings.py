"""On the synthetic panel, fixed gains reproduce the thesis' qualitative findings
(Fig. 4.1, 4.2, 4.5), for several panels and seeds, with plausible magnitudes."""

from __future__ import annotations

import numpy as np
import pytest

import comanip
from comanip.episodes.rollout import measure, run_episodes

GAINS = ("min", "nom", "max")
EPISODES = 60


def cell_means(panel_seed: int, seed: int) -> dict[tuple[str, int], dict[str, float]]:
    out = {}
    for fitts_id in (4, 6):
        for gain in GAINS:
            cfg = comanip.prepare(comanip.compose(
                [f"agent=fixed_{gain}", f"id={fitts_id}", f"panel.seed={panel_seed}"]
            ))
            per = measure(cfg, run_episodes(cfg, EPISODES, seed=seed))
            out[(gain, fitts_id)] = {k: float(np.nanmean([e[k] for e in per])) for k in per[0]}
    return out


# the default panel by default; two other (panel.seed, seed) pairs in the slow run
@pytest.fixture(scope="module", ids=lambda p: f"panel{p[0]}-seed{p[1]}", params=[
    (0, 0), pytest.param((1, 1), marks=pytest.mark.slow),
    pytest.param((2, 5), marks=pytest.mark.slow),
])  # fmt: skip
def means(request):
    return cell_means(*request.param)


def ordered(means, metric, fitts_id, decreasing):
    vals = [means[(g, fitts_id)][metric] for g in GAINS]
    pairs = zip(vals, vals[1:], strict=False)
    return all(a > b for a, b in pairs) if decreasing else all(a < b for a, b in pairs), vals


@pytest.mark.parametrize("fitts_id", [4, 6])
@pytest.mark.parametrize(
    ("metric", "decreasing"),
    [("F_ave", True), ("effort", True), ("movement_time", True), ("jerk", False)],
)
def test_trend_with_gain(means, metric, decreasing, fitts_id):
    ok, vals = ordered(means, metric, fitts_id, decreasing)
    assert ok, f"{metric} at ID {fitts_id} over min/nom/max: {vals}"


@pytest.mark.parametrize("gain", GAINS)
def test_id6_is_slower_and_overshoots_more(means, gain):
    assert means[(gain, 6)]["movement_time"] > means[(gain, 4)]["movement_time"]
    assert means[(gain, 6)]["overshoot"] > means[(gain, 4)]["overshoot"]


def test_success_and_magnitudes(means):
    for cell, m in means.items():
        assert m["success"] >= 0.9, (cell, m["success"])
        assert 10.0 <= m["peak_force"] <= 100.0, (cell, m["peak_force"])
        assert 0.1 <= m["peak_speed"] <= 0.6, (cell, m["peak_speed"])
        assert 0.5 <= m["movement_time"] <= 5.0, (cell, m["movement_time"])
