"""Metric definitions (docs/models.md, Metrics) on hand-made traces."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from comanip.sim.metrics import (
    APPROACH_FRACTION,
    JerkMeter,
    effort,
    episode_metrics,
    fitts_fit,
    jerk,
    mean_ci,
    parked_tick,
    summarize,
)


def test_streaming_jerk_equals_trace_jerk():
    rng = np.random.default_rng(0)
    v = np.cumsum(rng.normal(size=(3, 500)), axis=1) * 1e-3
    meter = JerkMeter(3, 0.008, 10.0, dtype=torch.float64)
    total = torch.zeros(3, dtype=torch.float64)
    for k in range(500):
        total += meter.step(torch.tensor(v[:, k]))
    for b in range(3):
        assert total[b].item() == pytest.approx(jerk(v[b], 0.008, 10.0), rel=1e-9)


def test_jerk_zero_for_rest_and_grows_with_roughness():
    assert jerk(np.zeros(100), 0.008, 10.0) == 0.0
    t = np.arange(500) * 0.008
    smooth = jerk(0.1 * np.sin(2 * np.pi * 0.5 * t), 0.008, 10.0)
    rough = jerk(0.1 * np.sin(2 * np.pi * 0.5 * t) + 0.002 * np.sin(2 * np.pi * 5 * t), 0.008, 10.0)
    assert rough > 2 * smooth


def test_effort_is_integral_of_power():
    F = np.full(125, 10.0)
    v = np.full(125, -0.2)
    assert effort(F, v, 0.008) == pytest.approx(10 * 0.2 * 1.0)


DT, D, W = 0.01, 0.4, 0.02


def handmade() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, v, F_h): still for 10 ticks, 0.2 m/s at 20 N for 200 ticks (0.4 m), then held."""
    v = np.concatenate([np.zeros(10), np.full(200, 0.2), np.zeros(100)])
    F = np.concatenate([np.zeros(10), np.full(200, 20.0), np.zeros(100)])
    return np.cumsum(v) * DT, v, F


def test_episode_metrics_on_a_handmade_trial():
    dt = DT
    x, v, F = handmade()
    m = episode_metrics(x, v, F, D=D, W=W, dt=dt, hold_ticks=50, jerk_cutoff=10.0)
    assert m["success"] == 1.0
    t_reach = int(np.flatnonzero(np.abs(x - D) <= W / 2)[0])
    assert m["movement_time"] == pytest.approx((t_reach - 10) * dt)
    assert m["F_ave"] == pytest.approx(20.0)
    assert m["v_ave"] == pytest.approx(0.2)
    assert m["overshoot"] == 0.0
    assert m["effort"] == pytest.approx(20 * 0.2 * 200 * dt)
    assert m["time_to_zone"] == m["movement_time"]
    # parked: the 50th tick in the zone completes the hold, counted from the onset (tick 10)
    assert m["completion_time"] == pytest.approx((t_reach + 50 - 10) * dt)


def test_movement_time_splits_into_transport_and_approach():
    dt = DT
    x, v, F = handmade()  # the approach begins at x = 0.36 (the last tenth)
    m = episode_metrics(x, v, F, D=D, W=W, dt=dt, hold_ticks=50, jerk_cutoff=10.0)
    t_near = int(np.flatnonzero(D - x <= APPROACH_FRACTION * D)[0])
    t_reach = int(np.flatnonzero(np.abs(x - D) <= W / 2)[0])
    assert 10 < t_near < t_reach
    assert m["transport_time"] == pytest.approx((t_near - 10) * dt)
    assert m["approach_time"] == pytest.approx((t_reach - t_near) * dt)
    assert m["transport_time"] + m["approach_time"] == pytest.approx(m["movement_time"])
    assert m["approach_effort"] == pytest.approx(20 * 0.2 * (210 - t_near) * dt)
    # a cart that starts inside the approach has no transport; one that never arrives, neither
    start = episode_metrics(x[t_near:], v[t_near:], F[t_near:], D=D, W=W, dt=dt, hold_ticks=50,
                            jerk_cutoff=10.0)  # fmt: skip
    assert start["transport_time"] == 0.0
    assert start["approach_time"] == pytest.approx(start["movement_time"])
    short = episode_metrics(x[:100], v[:100], F[:100], D=D, W=W, dt=dt, hold_ticks=50,
                            jerk_cutoff=10.0)  # fmt: skip
    assert all(np.isnan(short[k]) for k in ("transport_time", "approach_time", "approach_effort"))


def test_an_unparked_trial_completes_at_the_time_limit():
    dt, D, W = 0.01, 0.4, 0.02
    # reaches the zone and leaves it again before the hold is complete
    x = np.concatenate([np.linspace(0.0, 0.4, 100), np.full(20, 0.4), np.full(80, 0.45)])
    v = np.gradient(x, dt)
    m = episode_metrics(x, v, np.ones_like(x), D=D, W=W, dt=dt, hold_ticks=50, jerk_cutoff=10.0,
                        time_limit=15.0)  # fmt: skip
    assert m["success"] == 0.0 and m["completion_time"] == 15.0
    assert 0.5 < m["time_to_zone"] < 1.0  # it did get there


def test_overshoot_and_failure():
    dt, D, W = 0.01, 0.4, 0.02
    x = np.array([0.0, 0.2, 0.4, 0.45, 0.40, 0.35, 0.40, 0.40])
    v = np.gradient(x, dt)
    m = episode_metrics(x, v, np.ones_like(x), D=D, W=W, dt=dt, hold_ticks=5, jerk_cutoff=10.0)
    assert m["overshoot"] == 2.0
    assert m["success"] == 0.0


def test_never_reaching_gives_nan_movement_time():
    x = np.linspace(0, 0.1, 50)
    m = episode_metrics(
        x, np.gradient(x, 0.01), np.ones(50), D=0.4, W=0.02, dt=0.01, hold_ticks=5, jerk_cutoff=10.0
    )
    assert np.isnan(m["movement_time"]) and m["success"] == 0.0


def test_parked_tick_is_where_the_first_long_enough_run_ends():
    assert parked_tick(np.array([1, 1, 0, 1, 1, 1, 0], bool), 3) == 5
    assert parked_tick(np.array([1, 1, 0, 1, 1, 1, 0], bool), 4) is None
    assert parked_tick(np.zeros(4, bool), 1) is None


def test_fitts_fit_recovers_line():
    ids = [4, 4, 6, 6, 5]
    mt = [1.0 + 0.25 * i for i in ids]
    fit = fitts_fit(ids, mt)
    assert fit["a"] == pytest.approx(1.0) and fit["b"] == pytest.approx(0.25)
    assert fit["r2"] == pytest.approx(1.0)
    with pytest.raises(ValueError):
        fitts_fit([4, 4], [1.0, 2.0])


def test_mean_ci_and_summary_keys():
    mean, half = mean_ci([1.0, 2.0, 3.0, float("nan")])
    assert mean == 2.0 and half == pytest.approx(4.303 * 1.0 / np.sqrt(3), rel=1e-3)
    row = summarize(
        [{"success": 1.0, "effort": 2.0}, {"success": 0.0, "effort": 4.0}],
        metrics=("success", "effort"),
    )
    assert row["success_rate"] == 0.5 and "success_rate_ci95" in row and row["episodes"] == 2
