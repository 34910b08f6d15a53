"""Run a controller in a hard 125 Hz loop: ``python -m comanip.deploy robot=sim`` (the
simulator in wall-clock time) or ``robot=ur_rtde robot.host=... sensor=netft sensor.host=...``.

Each tick (8 ms): read the force sensor and the robot's velocity, ``Controller.step`` (intent,
agent, schedule, shield, admittance), send the speed command, wait for the next deadline. A
watchdog stops the robot (speed 0, then the loop ends) when the sensor is silent for
``deploy.sensor_timeout`` or a tick overruns ``deploy.watchdog`` (armed after the first tick,
which warms up); Ctrl-C stops it cleanly.
The garbage collector is off inside the loop (collected before and after), and the loop
thread asks for real-time scheduling (``SCHED_FIFO`` at ``deploy.realtime_priority``) and
locked memory (``deploy.lock_memory``); both are best effort (a notice says what the OS
refused) and undone after the loop.

Every trial is written in the trial-store format (``trials/`` in the run dir), so
``python -m comanip.analyze data.store=RUN_DIR/trials`` reads online trials directly, and
``deploy.json`` reports the timing: tick latency percentiles and missed deadlines.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import logging
import math
import os
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from omegaconf import DictConfig

from comanip.config import ConfigError, component, validate
from comanip.robot.drivers import SimRobot, SimWorld
from comanip.robot.export import reference_spec
from comanip.robot.runtime import Controller
from comanip.stages.resolve import prepare
from comanip.utils import seed_everything, write_json

log = logging.getLogger(__name__)
_MCL_CURRENT, _MCL_FUTURE = 1, 2  # mlockall flags


def cpu_steal_seconds() -> float | None:
    """CPU time the hypervisor gave to other guests (all CPUs, /proc/stat), None off Linux.

    No scheduling policy inside a virtual machine can win that time back: when it grows
    during a trial, missed deadlines are the host's, not the loop's."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


@contextmanager
def realtime(priority: int, lock_memory: bool, say=print):
    """Real-time scheduling and locked memory for the loop thread, undone on exit.

    Preemption by other processes, not sleep granularity, is what makes a 125 Hz loop miss
    deadlines on a shared machine; ``SCHED_FIFO`` lets the loop preempt them instead. Both
    requests are best effort (they need CAP_SYS_NICE / CAP_IPC_LOCK or root)."""
    undo, got = [], []
    if priority > 0 and hasattr(os, "sched_setscheduler"):
        policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            undo.append(lambda: os.sched_setscheduler(0, policy, param))
            got.append(f"SCHED_FIFO {priority}")
        except OSError as e:
            say(f"comanip: real-time scheduling refused ({e.strerror}); running at normal "
                "priority, expect missed deadlines on a loaded machine")  # fmt: skip
    libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True) if lock_memory else None
    if libc is not None:
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0:
            undo.append(libc.munlockall)
            got.append("memory locked")
        else:
            say(f"comanip: mlockall refused ({os.strerror(ctypes.get_errno())}); memory not "
                "locked")  # fmt: skip
    try:
        yield got
    finally:
        for f in reversed(undo):
            f()


def control_loop(ctrl: Controller, robot, sensor, dt: float, duration: float,
                 sensor_timeout: float, watchdog: float, done=lambda: False) -> dict:  # fmt: skip
    """The hard loop. Returns the per-tick record and the timing report."""
    ctrl.reset()
    rec = {k: [] for k in ("t", "x", "v", "F_h", "G_H", "v_ref")}
    latency, stop_reason = [], "duration"
    last_force, silent_since = 0.0, None
    missed = 0
    gc.collect()
    gc.disable()
    start = time.perf_counter()
    deadline = start
    try:
        for k in range(int(math.ceil(duration / dt))):
            t0 = time.perf_counter()
            reading = sensor.read()
            if reading is None:
                silent_since = silent_since if silent_since is not None else t0
                if t0 - silent_since > sensor_timeout:
                    stop_reason = "sensor silent"
                    break
                reading = last_force  # hold the last force within the timeout
            else:
                silent_since = None
            F, v = float(reading), robot.velocity()
            last_force = F
            G, v_ref, stop = ctrl.step(F, v)
            robot.speed(0.0 if stop else v_ref)
            latency.append(time.perf_counter() - t0)
            for key, value in (("t", k * dt), ("x", robot.position()), ("v", v), ("F_h", F),
                               ("G_H", G), ("v_ref", v_ref)):  # fmt: skip
                rec[key].append(value)
            if stop:  # a latched stop ends the trial: the robot holds still
                stop_reason = f"shield stop: {ctrl.stop_reason}"
                break
            if done():
                stop_reason = "trial finished"
                break
            if k == 0:  # the first tick warms up (lazy imports, first calls): arm after it
                deadline = time.perf_counter()
            deadline += dt
            slack = deadline - time.perf_counter()
            if slack < 0:
                missed += 1
                if -slack > watchdog:
                    stop_reason = "deadline overrun"
                    break
                deadline = time.perf_counter()  # do not try to catch up
            else:
                _sleep_until(deadline)
    except KeyboardInterrupt as stop:  # Ctrl-C, or SIGTERM (comanip.utils.Terminated)
        stop_reason = str(stop) or "interrupted"
    finally:
        robot.stop()
        gc.enable()
    lat = np.array(latency) * 1e6
    n = len(rec["t"])
    report = {
        "ticks": n, "wall_s": time.perf_counter() - start, "stop_reason": stop_reason,
        "missed_deadlines": missed,
        "latency_us": {q: float(np.percentile(lat, p)) if lat.size else float("nan")
                       for q, p in (("median", 50), ("p99", 99), ("p999", 99.9), ("max", 100))},
        "shield": {"clips": ctrl.clips, "faults": ctrl.faults, "stops": ctrl.stops,
                   "stop_reason": ctrl.stop_reason or None},
    }  # fmt: skip
    record = {k: np.asarray(vals[:n], dtype=np.float32) for k, vals in rec.items()}
    return {"record": record, "report": report}


def _sleep_until(deadline: float) -> None:
    """Sleep most of the way, spin the last half millisecond (the OS sleeps coarsely)."""
    while True:
        left = deadline - time.perf_counter()
        if left <= 0:
            return
        if left > 0.0015:
            time.sleep(left - 0.001)


# --------------------------------------------------------------------------- the command
def make_parts(cfg: DictConfig):
    """(world, robot, sensor), each built by its schema; the simulated world only if asked."""
    robot, sensor = component(cfg, "robot"), component(cfg, "sensor")
    world = SimWorld(cfg, int(cfg.seed)) if robot.needs_world or sensor.needs_world else None
    if robot.needs_world != sensor.needs_world:
        raise ConfigError("sensor", "sensor=sim needs robot=sim and robot=sim needs sensor=sim "
                          "(the simulated person pushes the simulated cart)")  # fmt: skip
    return world, robot.build(cfg, world), sensor.build(cfg, world)


def run(cfg: DictConfig, run_dir: Path) -> dict:
    from comanip.artifacts.store import write_store

    validate(cfg)
    if not cfg.safety.enabled:
        raise ConfigError("safety.enabled", "deploy never runs without the shield")
    d = cfg.deploy
    if d.controller != "auto":  # an export holds the estimator and agent: check it first
        ctrl = Controller.from_export(d.controller, expect=reference_spec(cfg))
        cfg = prepare(cfg, skip=("intent", "agent"))  # only the simulated person, if any
    else:
        cfg = prepare(cfg)
        ctrl = Controller.from_checkpoints(cfg)
    seed_everything(int(cfg.seed))
    run_dir = Path(run_dir)
    world, robot, sensor = make_parts(cfg)
    if world is not None:
        robot.G_H = ctrl.G
    try:
        steal = cpu_steal_seconds()
        with realtime(int(d.realtime_priority), bool(d.lock_memory)) as granted:
            out = control_loop(
                ctrl, _GainTap(robot, ctrl) if world is not None else robot, sensor,
                float(cfg.plant.dt), float(d.duration), float(d.sensor_timeout),
                float(d.watchdog),
                done=(lambda: world.done) if world is not None else (lambda: False),
            )  # fmt: skip
    finally:
        sensor.close()
        robot.close()
    rec, report = out["record"], out["report"]
    report["realtime"] = granted
    after = cpu_steal_seconds()
    report["cpu_steal_s"] = None if steal is None or after is None else after - steal
    n = report["ticks"]
    success = bool(world.sim["success"][0]) if world is not None else None
    report["success"] = success
    if world is not None:
        sent = np.asarray(robot.sent, dtype=np.float64)
        report["commands"] = {"sent": int(sent.size), "max_abs": float(np.abs(sent).max(initial=0)),
                              "all_finite": bool(np.isfinite(sent).all())}  # fmt: skip
    if n:
        arrays = {k: rec[k] for k in ("t", "x", "v", "F_h", "G_H")}
        arrays["F_r"] = np.full(n, np.nan, dtype=np.float32)
        trial = {"trial": 0, "subject": int(d.subject), "id": int(cfg.id),
                 "condition": str(d.condition), "session": 0, "rep": 0,
                 "F_r_missing": True}  # fmt: skip
        write_store(run_dir / "trials", [trial], [arrays], source=f"deploy:{cfg.robot.kind}",
                    D=float(cfg.task.D), config_hash="deploy")  # fmt: skip
    write_json(run_dir / "deploy.json", report)
    lat = report["latency_us"]
    print(f"deploy ({cfg.robot.kind}): {n} ticks in {report['wall_s']:.2f} s, stopped: "
          f"{report['stop_reason']}, missed deadlines {report['missed_deadlines']}, tick latency "
          f"median {lat['median']:.0f} us, p99 {lat['p99']:.0f} us, max {lat['max']:.0f} us"
          + (f", success {success}" if success is not None else "")
          + (f" ({', '.join(granted)})" if granted else "")
          + (f"; the hypervisor took {report['cpu_steal_s'] * 1e3:.0f} ms of CPU meanwhile"
             if report["cpu_steal_s"] else ""))  # fmt: skip
    return report


class _GainTap:
    """Passes the controller's gain to the simulated person with each speed command."""

    def __init__(self, robot: SimRobot, ctrl: Controller):
        self.robot, self.ctrl = robot, ctrl

    def __getattr__(self, name):
        return getattr(self.robot, name)

    def speed(self, v_ref: float) -> None:
        self.robot.G_H = self.ctrl.G
        self.robot.speed(v_ref)
