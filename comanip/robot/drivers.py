"""The robot's and the sensor's drivers (simulated, Universal Robots, ATI Net F/T) and their
schemas: ``robot=sim|ur_rtde`` and ``sensor=sim|netft`` are each built by their schema's
``build(cfg, world)``; the simulated pair shares one :class:`SimWorld`.
"""

from __future__ import annotations

import logging
import math
import socket
import struct
import threading
import time
from dataclasses import dataclass, field
from typing import ClassVar, Protocol

from omegaconf import DictConfig

from comanip.config import component, require, require_positive, schema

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
        from tensordict import TensorDict

        from comanip.config import derive
        from comanip.episodes.env import make_env
        from comanip.intent.estimator import NoIntentConfig

        self.torch = torch
        # the person and the cart only: the controller is the runtime's, not the env's
        world = derive(cfg, intent=NoIntentConfig(window=int(cfg.intent.window)))
        self.env = make_env(world, batch_size=1, seed=seed)
        G_fixed = component(cfg, "agent").pinned_gain(cfg)  # the person starts at that gain
        start = None if G_fixed is None else {"G_fixed": torch.tensor([G_fixed])}
        self.env.reset(None if start is None else TensorDict(start, batch_size=[1]))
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



# --------------------------------------------------------------------------- schemas
@schema("robot", "sim")
@dataclass
class SimRobotConfig:
    """The simulator in wall-clock time (the configured person pushes the cart)."""

    kind: str = "sim"
    max_speed: float = 0.6  # m/s, as the UR driver's clamp

    def validate(self) -> None:
        require(self.kind == "sim", "kind", "must be 'sim' for this schema")
        require_positive(self, "max_speed")

    needs_world: ClassVar[bool] = True

    def build(self, cfg: DictConfig, world: SimWorld | None) -> SimRobot:
        return SimRobot(world, float(self.max_speed))


@schema("robot", "ur_rtde")
@dataclass
class URRobotConfig:
    """A Universal Robots arm through ur_rtde (speedL along one base axis)."""

    kind: str = "ur_rtde"
    host: str = ""
    axis: int = 0  # base-frame axis of the rail: 0 x, 1 y, 2 z
    acceleration: float = 1.0  # m/s^2 for speedL
    max_speed: float = 0.6  # m/s, below the robot's own limits

    def validate(self) -> None:
        require(self.kind == "ur_rtde", "kind", "must be 'ur_rtde' for this schema")
        require(bool(self.host), "host", "give the robot's address: robot.host=192.168.1.10")
        require(self.axis in (0, 1, 2), "axis", "0, 1 or 2")
        require_positive(self, "acceleration", "max_speed")

    needs_world: ClassVar[bool] = False

    def build(self, cfg: DictConfig, world: SimWorld | None) -> URRobot:
        return URRobot(self.host, self.axis, self.acceleration, self.max_speed,
                       float(cfg.plant.dt))  # fmt: skip


@schema("sensor", "sim")
@dataclass
class SimSensorConfig:
    kind: str = "sim"
    silent_after: float = 0.0  # s: the sensor stops answering (watchdog tests); 0 = never
    # [[time s, value N], ...]: readings replaced at those times (nan, 1e6: a broken sensor)
    glitches: list[list[float]] = field(default_factory=list)

    def validate(self) -> None:
        require(self.kind == "sim", "kind", "must be 'sim' for this schema")
        require(self.silent_after >= 0, "silent_after", "must be >= 0")
        for g in self.glitches:
            require(len(g) == 2 and g[0] >= 0, "glitches", "pairs [time s >= 0, value N]")

    needs_world: ClassVar[bool] = True

    def build(self, cfg: DictConfig, world: SimWorld | None) -> SimSensor:
        return SimSensor(world, float(self.silent_after), float(cfg.plant.dt),
                         [(float(t), float(v)) for t, v in self.glitches])  # fmt: skip


@schema("sensor", "netft")
@dataclass
class NetFTSensorConfig:
    """ATI Net F/T, RDT over UDP (port 49152)."""

    kind: str = "netft"
    host: str = ""
    axis: int = 0  # Fx, Fy, Fz
    counts_per_force: float = 1000000.0  # the sensor's calibration (see its web page)
    sign: float = 1.0  # +1 if pushing the cart forward reads positive

    def validate(self) -> None:
        require(self.kind == "netft", "kind", "must be 'netft' for this schema")
        require(bool(self.host), "host", "give the sensor's address: sensor.host=192.168.1.1")
        require(self.axis in (0, 1, 2), "axis", "0, 1 or 2")
        require_positive(self, "counts_per_force")

    needs_world: ClassVar[bool] = False

    def build(self, cfg: DictConfig, world: SimWorld | None) -> NetFTSensor:
        return NetFTSensor(self.host, self.axis, self.counts_per_force,
                           float(cfg.deploy.sensor_timeout), self.sign)  # fmt: skip
