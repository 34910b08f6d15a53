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
import socket
import struct
import threading
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Protocol

import numpy as np
from omegaconf import DictConfig

from comanip.config import ConfigError, validate
from comanip.robot.export import reference_spec
from comanip.robot.runtime import Controller
from comanip.stages.resolve import prepare
from comanip.utils import seed_everything, write_json

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------- interfaces
class Sensor(Protocol):
    def read(self) -> float | None:
        """The newest force along the rail (N), or None if no fresh sample arrived."""

    def close(self) -> None: ...


class Robot(Protocol):
    def velocity(self) -> float:
        """The cart's velocity along the rail (m/s)."""

    def position(self) -> float: ...

    def speed(self, v_ref: float) -> None:
        """Command a velocity along the rail for the next tick."""

    def stop(self) -> None: ...

    def close(self) -> None: ...


def clamp_speed(v_ref: float, max_speed: float) -> float:
    """The speed a driver may send: finite first (NaN or inf -> 0, never the limit, since
    ``max(-m, min(m, nan))`` is ``m``), then within ``+-max_speed``."""
    v = float(v_ref)
    if not math.isfinite(v):
        return 0.0
    return max(-max_speed, min(max_speed, v))


# --------------------------------------------------------------------------- simulation
class SimWorld:
    """The simulated cart and person, one tick per robot command (for ``robot=sim``)."""

    def __init__(self, cfg: DictConfig, seed: int):
        import torch

        from comanip.episodes.env import make_env

        self.torch = torch
        self.env = make_env(cfg, batch_size=1, seed=seed)
        self.env.reset()
        self.sim = self.env.sim
        self.tick = 0

    def force(self) -> float:
        with self.torch.no_grad():
            self.env.human(self.sim, gen=self.env.rng)
        return float(self.sim["F_h"][0])

    def advance(self, v_ref: float, G_H: float) -> None:
        t = self.torch
        with t.no_grad():
            x, v, a = self.env.plant.step_robot(self.env.plant_state, t.tensor([float(v_ref)]))
            self.sim["x"], self.sim["v"], self.sim["a"] = x, v, a
            self.sim["G_H"] = t.tensor([float(G_H)])
            tick = self.sim["tick"]
            success, truncated = self.env.task.update(self.env.task_state, x, tick,
                                                      t.ones(1, dtype=t.bool))  # fmt: skip
            self.sim["tick"] = tick + 1
            self.sim["success"] |= success
            self.sim["done"] |= success | truncated
        self.tick += 1

    @property
    def done(self) -> bool:
        return bool(self.sim["done"][0])


class SimSensor:
    """The simulated person's force; silent (None) after ``silent_after`` s, if set;
    ``glitches`` [(time s, value N), ...] replace the reading at those times (a NaN, a 1e6 N
    spike: what a broken sensor or cable sends)."""

    def __init__(self, world: SimWorld, silent_after: float, dt: float,
                 glitches: list[tuple[float, float]] = ()):  # fmt: skip
        self.world, self.silent_after, self.dt = world, silent_after, dt
        self.glitches = {int(round(t / dt)): float(value) for t, value in glitches}

    def read(self) -> float | None:
        if self.silent_after > 0 and self.world.tick * self.dt >= self.silent_after:
            return None
        force = self.world.force()
        return self.glitches.get(self.world.tick, force)

    def close(self) -> None:
        pass


class SimRobot:
    def __init__(self, world: SimWorld, max_speed: float):
        self.world, self.max_speed = world, max_speed
        self.G_H = 1.0
        self.sent: list[float] = []  # every speed command, as the robot got it

    def velocity(self) -> float:
        return float(self.world.sim["v"][0])

    def position(self) -> float:
        return float(self.world.sim["x"][0])

    def speed(self, v_ref: float) -> None:
        v = clamp_speed(v_ref, self.max_speed)
        self.sent.append(v)
        self.world.advance(v, self.G_H)

    def stop(self) -> None:
        self.sent.append(0.0)
        self.world.advance(0.0, self.G_H)

    def close(self) -> None:
        pass


# --------------------------------------------------------------------------- hardware
class URRobot:
    """A UR arm through ``ur_rtde``: speedL along one base axis at the loop rate. The robot's
    own safety configuration (joint and TCP limits, protective stops) stays in charge."""

    def __init__(self, host: str, axis: int, acceleration: float, max_speed: float, dt: float):
        try:
            import rtde_control
            import rtde_receive
        except ImportError as err:
            raise RuntimeError(
                "robot=ur_rtde needs the ur_rtde package: pip install ur_rtde"
            ) from err
        self.control = rtde_control.RTDEControlInterface(host)
        self.receive = rtde_receive.RTDEReceiveInterface(host)
        self.axis, self.acceleration, self.max_speed, self.dt = axis, acceleration, max_speed, dt

    def velocity(self) -> float:
        return float(self.receive.getActualTCPSpeed()[self.axis])

    def position(self) -> float:
        return float(self.receive.getActualTCPPose()[self.axis])

    def speed(self, v_ref: float) -> None:
        if not math.isfinite(float(v_ref)):  # never clamp a NaN: it would become max speed
            self.stop()
            return
        twist = [0.0] * 6
        twist[self.axis] = clamp_speed(v_ref, self.max_speed)
        self.control.speedL(twist, self.acceleration, self.dt)

    def stop(self) -> None:
        self.control.speedStop(self.acceleration * 4)

    def close(self) -> None:
        self.control.stopScript()


class NetFTSensor:
    """ATI Net F/T over its RDT UDP stream: a request starts high-speed streaming; records are
    big-endian (rdt seq, ft seq, status, Fx, Fy, Fz, Tx, Ty, Tz) in counts. A thread keeps the
    newest sample; ``read`` returns it when fresher than ``timeout``."""

    PORT = 49152

    def __init__(self, host: str, axis: int, counts_per_force: float, timeout: float,
                 sign: float = 1.0):  # fmt: skip
        self.addr = (host, self.PORT)
        self.axis, self.scale, self.timeout, self.sign = axis, counts_per_force, timeout, sign
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.settimeout(0.1)
        self.sock.sendto(struct.pack(">HHI", 0x1234, 2, 0), self.addr)  # start streaming
        self.latest: tuple[float, float] | None = None
        self.running = True
        self.thread = threading.Thread(target=self._listen, daemon=True)
        self.thread.start()

    def _listen(self) -> None:
        while self.running:
            try:
                data, _ = self.sock.recvfrom(36)
            except OSError:
                continue
            if len(data) == 36:
                values = struct.unpack(">IIIiiiiii", data)
                self.latest = (time.perf_counter(), self.sign * values[3 + self.axis] / self.scale)

    def read(self) -> float | None:
        sample = self.latest
        if sample is None or time.perf_counter() - sample[0] > self.timeout:
            return None
        return sample[1]

    def close(self) -> None:
        self.running = False
        try:
            self.sock.sendto(struct.pack(">HHI", 0x1234, 0, 0), self.addr)  # stop streaming
        finally:
            self.sock.close()


# --------------------------------------------------------------------------- the loop
_MCL_CURRENT, _MCL_FUTURE = 1, 2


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
    r, s = cfg.robot, cfg.sensor
    world = SimWorld(cfg, int(cfg.seed)) if r.kind == "sim" else None
    if r.kind == "sim":
        robot = SimRobot(world, float(r.max_speed))
    else:
        robot = URRobot(r.host, int(r.axis), float(r.acceleration), float(r.max_speed),
                        float(cfg.plant.dt))  # fmt: skip
    if s.kind == "sim":
        if world is None:
            raise ValueError("sensor=sim needs robot=sim (the simulated person pushes the cart)")
        sensor = SimSensor(world, float(s.silent_after), float(cfg.plant.dt),
                           [tuple(g) for g in s.glitches])  # fmt: skip
    else:
        sensor = NetFTSensor(s.host, int(s.axis), float(s.counts_per_force),
                             float(cfg.deploy.sensor_timeout), float(s.sign))  # fmt: skip
    return world, robot, sensor


def run(cfg: DictConfig, run_dir: Path) -> dict:
    from comanip.artifacts.store import write_store

    validate(cfg)
    cfg = prepare(cfg)
    seed_everything(int(cfg.seed))
    run_dir = Path(run_dir)
    d = cfg.deploy
    if not cfg.safety.enabled:
        raise ConfigError("safety.enabled", "deploy never runs without the shield")
    ctrl = (Controller.from_export(d.controller, expect=reference_spec(cfg))
            if d.controller != "auto" else Controller.from_checkpoints(cfg))  # fmt: skip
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
