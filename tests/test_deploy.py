"""The 125 Hz deployment loop against the simulator in wall-clock time, and its watchdog."""

from __future__ import annotations

import json

import comanip
from comanip.analysis import trial_metrics
from comanip.data import TrialStore
from comanip.deploy import run


def test_sim_deploy_keeps_125_hz_parks_and_writes_a_trial(intent_checkpoint, tmp_path):
    cfg = comanip.compose(
        [
            "agent=ann",
            "human=parametric",
            "id=4",
            "robot=sim",
            f"intent.checkpoint={intent_checkpoint}",
            "deploy.duration=5",
            # this shared VM's own sleep overshoots by > 5 ms ~2 % of the time (README): the
            # watchdog is loosened and missed deadlines are bounded rather than required zero
            "deploy.watchdog=0.25",
        ]
    )
    report = run(cfg, tmp_path)
    assert report["stop_reason"] == "trial finished" and report["success"]
    assert report["missed_deadlines"] <= 0.05 * report["ticks"]
    assert report["latency_us"]["median"] < 4000  # compute well inside the 8 ms tick
    assert abs(report["wall_s"] - report["ticks"] * 0.008) < 0.15 * report["wall_s"]
    assert json.loads((tmp_path / "deploy.json").read_text())["ticks"] == report["ticks"]
    store = TrialStore.load(tmp_path / "trials")
    assert len(store) == 1 and store.trials[0]["condition"] == "adaptive"
    m = trial_metrics(store, cfg)[0]
    assert m["success"] == 1.0 and m["movement_time"] > 0.5


def test_watchdog_stops_when_the_sensor_goes_silent(tmp_path):
    cfg = comanip.compose(
        [
            "agent=fixed_nom",
            "human=parametric",
            "id=6",
            "robot=sim",
            "sensor.silent_after=0.5",
            "deploy.duration=5",
            "deploy.watchdog=0.25",
        ]
    )
    report = run(cfg, tmp_path)
    assert report["stop_reason"] == "sensor silent"
    # 0.5 s of answers, then at most the timeout (50 ms) of held values
    assert 0.5 <= report["ticks"] * 0.008 <= 0.5 + 0.05 + 0.02  # ticks, not wall time
