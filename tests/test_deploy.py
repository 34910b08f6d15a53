"""The 125 Hz deployment loop against the simulator in wall-clock time, and its watchdog."""

from __future__ import annotations

import json

import comanip
from comanip.artifacts.store import TrialStore
from comanip.episodes.analysis import trial_metrics
from comanip.robot.loop import run


def test_sim_deploy_keeps_125_hz_parks_and_writes_a_trial(intent_checkpoint, tmp_path):
    cfg = comanip.compose(
        [
            "agent=ann",
            "human=parametric",
            "id=4",
            "robot=sim",
            f"intent.checkpoint={intent_checkpoint}",
            "deploy.duration=8",  # parks in ~4 s; the margin is for a loaded machine
            # on this shared VM the hypervisor deschedules the CPU for 5-70 ms ~2 % of ticks,
            # SCHED_FIFO or not (README): the watchdog is loosened and missed deadlines are
            # bounded rather than required zero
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
            "deploy.duration=8",  # parks in ~4 s; the margin is for a loaded machine
            "deploy.watchdog=0.25",
        ]
    )
    report = run(cfg, tmp_path)
    assert report["stop_reason"] == "sensor silent"
    # 0.5 s of answers, then at most the timeout (50 ms) of held values
    assert 0.5 <= report["ticks"] * 0.008 <= 0.5 + 0.05 + 0.02  # ticks, not wall time


def test_realtime_is_undone_after_the_loop_and_a_refusal_is_only_a_notice(monkeypatch):
    import os

    from comanip.robot.loop import realtime

    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    with realtime(10, lock_memory=False, say=lambda m: None) as granted:
        inside = os.sched_getscheduler(0)
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before
    assert inside == (os.SCHED_FIFO if granted else before[0])

    def refuse(*args):
        raise PermissionError(1, "Operation not permitted")

    said = []
    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    with realtime(10, lock_memory=False, say=said.append) as granted:
        pass
    assert granted == [] and "refused" in said[0]


def test_cpu_steal_is_read_on_linux():
    import sys

    from comanip.robot.loop import cpu_steal_seconds

    steal = cpu_steal_seconds()
    assert (steal is None) if not sys.platform.startswith("linux") else steal >= 0.0
