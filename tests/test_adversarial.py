"""What a broken sensor or a hostile file sends: the velocity command stays finite and bounded,
a stop latches, and nothing outside the tool's own folders changes.

The runtime (NumPy), the env (torch) and the deploy loop (simulated robot) are fed NaN, inf,
1e6 N spikes, stuck and alternating streams."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import comanip
from comanip.robot.drivers import URRobot, clamp_speed
from comanip.robot.loop import run as deploy
from comanip.robot.runtime import Controller, ExportError

CFG = comanip.prepare(comanip.compose(["agent=fixed_nom", "human=parametric"]))
V_LIMIT = float(CFG.safety.v_limit)
F_RANGE = float(CFG.safety.force_range)

sample = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e6, -1e6, 0.0, 30.0, -30.0]),
)


def _stuck(value):
    return st.integers(1, 120).map(lambda n: [value] * n)


def _alternating(a, b):
    return st.integers(2, 120).map(lambda n: [a if k % 2 else b for k in range(n)])


force_stream = st.one_of(
    st.lists(sample, min_size=1, max_size=300),
    sample.flatmap(_stuck),
    st.tuples(sample, sample).flatmap(lambda ab: _alternating(*ab)),
)
velocity_stream = st.lists(
    st.one_of(st.floats(-0.5, 0.5), st.sampled_from([math.nan, math.inf, 50.0])), max_size=300
)


@pytest.fixture(scope="module")
def ann_controller(intent_checkpoint):
    cfg = comanip.compose(
        ["agent=ann", "human=parametric", f"intent.checkpoint={intent_checkpoint}"]
    )
    return Controller.from_checkpoints(cfg)


def _drive(ctrl: Controller, forces, velocities):
    ctrl.reset()
    out = []
    for k, F in enumerate(forces):
        v = velocities[k] if k < len(velocities) else 0.0
        out.append(ctrl.step(F, v))
    return out


def _check_commands(out, ctrl):
    stopped = False
    for G, v_ref, stop in out:
        assert math.isfinite(v_ref) and abs(v_ref) <= V_LIMIT, v_ref
        assert math.isfinite(G) and CFG.plant.G_min <= G <= CFG.plant.G_max
        assert stop or not stopped  # a stop stays latched
        if stop:
            assert v_ref == 0.0
        stopped = stop
    assert ctrl.stop == stopped


@settings(max_examples=150, deadline=None)
@given(force_stream, velocity_stream)
def test_runtime_command_is_finite_bounded_and_stops_latch(ann_controller, forces, velocities):
    out = _drive(ann_controller, forces, velocities)
    _check_commands(out, ann_controller)
    spikes = [k for k, F in enumerate(forces) if math.isfinite(F) and abs(F) > F_RANGE]
    if spikes:  # a force no person can push: the stop latches on that very tick
        assert all(out[k][2] for k in range(spikes[0], len(out)))


def test_one_nan_force_is_held_not_turned_into_speed(ann_controller):
    ctrl = ann_controller
    clean = _drive(ctrl, [20.0] * 100, [0.05] * 100)
    glitch = _drive(ctrl, [20.0] * 50 + [math.nan] + [20.0] * 49, [0.05] * 100)
    assert not ctrl.stop
    v_clean = np.array([o[1] for o in clean])
    v_glitch = np.array([o[1] for o in glitch])
    assert np.isfinite(v_glitch).all()
    # the NaN tick repeats the last good force: the command follows the clean run's closely
    assert np.max(np.abs(v_glitch - v_clean)) < 0.02


def test_force_spike_stops_and_says_why(ann_controller):
    out = _drive(ann_controller, [20.0] * 30 + [1e6] + [20.0] * 30, [0.05] * 61)
    assert [o[2] for o in out].index(True) == 30
    assert all(o[1] == 0.0 for o in out[30:])
    assert ann_controller.stop_reason == "force out of range"


def test_lasting_sensor_fault_stops(ann_controller):
    out = _drive(ann_controller, [20.0] * 10 + [math.nan] * 60, [0.05] * 70)
    assert out[-1][2] and ann_controller.stop_reason == "sensor fault"
    first = [o[2] for o in out].index(True)
    ticks = round(float(CFG.safety.max_fault_time) / float(CFG.plant.dt))
    assert first == 10 + ticks + 1  # the shield judges the last tick's reading


def test_command_over_the_limit_latches_the_stop(ann_controller):
    # 400 N is inside the sensor's range, but G K F = 10 m/s is far above v_limit
    out = _drive(ann_controller, [400.0] * 400, [0.0] * 400)
    assert out[-1][2] and ann_controller.stop_reason == "command limit"
    _check_commands(out, ann_controller)


@pytest.mark.parametrize("G0", [10.0, -5.0, math.nan, math.inf, "1"])
def test_reset_refuses_a_gain_outside_the_plant(ann_controller, G0):
    with pytest.raises(ValueError, match="G0 must be a gain"):
        ann_controller.reset(G0=G0)
    G_max = float(CFG.plant.G_max)
    ann_controller.reset(G0=G_max)  # the bounds themselves are fine
    assert G_max == ann_controller.G


# ------------------------------------------------------------------ exports
def _export(tmp_path, ctrl, edit):
    path = ctrl.export(tmp_path / "c.npz")
    with np.load(path, allow_pickle=False) as data:
        spec = json.loads(str(data["__spec__"]))
        arrays = {k: data[k] for k in data.files if k != "__spec__"}
    edit(spec, arrays)
    np.savez(path, __spec__=np.array(json.dumps(spec)), **arrays)
    return path


def _set_shield(key, value):
    return lambda spec, arrays: spec["shield"].__setitem__(key, value)


def _widen(spec, arrays):
    spec["G_max"] = spec["shield"]["G_max"] = 50.0


def _nan_weight(spec, arrays):
    arrays["intent/W0"][0, 0] = np.nan


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (_set_shield("enabled", False), "shield switched off"),
        (_widen, "does not fit this robot's config: G_max"),
        (_set_shield("v_limit", 5.0), "shield.v_limit"),
        (_set_shield("force_range", math.inf), "finite numbers"),
        (_nan_weight, "weights intent/W0 are not finite"),
        (lambda spec, arrays: spec.pop("shield"), "missing 'shield'"),
    ],
    ids=["shield_off", "G_max_50", "looser_v_limit", "inf_force_range", "nan_weight", "no_shield"],
)
def test_export_that_could_command_more_is_refused(ann_controller, tmp_path, edit, match):
    from comanip.robot.export import reference_spec

    cfg = comanip.compose(["agent=ann", "human=parametric"])
    path = _export(tmp_path, ann_controller, edit)
    with pytest.raises(ExportError, match=match):
        Controller.from_export(path, expect=reference_spec(cfg))


def test_garbage_export_is_one_clear_error(tmp_path):
    path = tmp_path / "c.npz"
    path.write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(ExportError, match="not a readable runtime export"):
        Controller.from_export(path)


# ------------------------------------------------------------------ the torch env
class StreamHuman:
    """The panel's person, whose force reading is replaced by a stream (a broken sensor)."""

    def __init__(self, human, stream):
        self.human, self.stream, self.k = human, stream, 0

    def __getattr__(self, name):
        return getattr(self.human, name)

    def __call__(self, sim, gen=None):
        self.human(sim, gen=gen)
        if self.k < len(self.stream):  # as a float32 sensor reads it (1e300 -> inf)
            with np.errstate(over="ignore"):
                value = float(np.float32(self.stream[self.k]))
            sim["F_h"] = torch.full_like(sim["F_h"], value)
        self.k += 1


def _env_commands(stream):
    env = comanip.make_env(CFG, batch_size=2, seed=0)
    env.reset()
    object.__setattr__(env, "human", StreamHuman(env.human, stream))  # env is an nn.Module
    sent = []
    step_robot = env.plant.step_robot

    def spy(state, v_ref):
        sent.append(v_ref.clone())
        return step_robot(state, v_ref)

    env.plant.step_robot = spy
    td = env.reset()
    for _ in range(math.ceil(len(stream) / env.decision_ticks) + 1):
        td["action"] = torch.full((2,), 2)
        td = env.step(td)["next"]
    return env, torch.stack(sent)


@settings(max_examples=25, deadline=None)
@given(force_stream)
def test_env_command_is_finite_and_bounded_whatever_the_force(stream):
    env, sent = _env_commands(stream)
    assert torch.isfinite(sent).all() and sent.abs().max() <= V_LIMIT
    assert torch.isfinite(env.plant_state["adm"]).all()
    with np.errstate(over="ignore"):
        read = [float(np.float32(F)) for F in stream]
    if any(math.isfinite(F) and abs(F) > F_RANGE for F in read):
        assert bool(env.sim["shield", "stop"].all())


def test_env_and_runtime_stop_for_the_same_reason():
    env, _ = _env_commands([20.0] * 30 + [1e6])
    from comanip.sim.safety import stop_reason

    assert stop_reason(env.sim["shield"]) == "force out of range"


# ------------------------------------------------------------------ drivers and the deploy loop
def test_driver_clamp_checks_finiteness_first():
    assert clamp_speed(math.nan, 0.6) == 0.0
    assert clamp_speed(math.inf, 0.6) == 0.0 and clamp_speed(-math.inf, 0.6) == 0.0
    assert clamp_speed(5.0, 0.6) == 0.6 and clamp_speed(-0.2, 0.6) == -0.2


def test_ur_driver_stops_on_a_nan_command():
    calls = []

    class FakeControl:
        def speedL(self, twist, acc, dt):
            calls.append(("speedL", twist[0]))

        def speedStop(self, acc):
            calls.append(("stop", None))

    robot = URRobot.__new__(URRobot)
    robot.control, robot.axis, robot.acceleration, robot.max_speed, robot.dt = (
        FakeControl(), 0, 1.0, 0.6, 0.008)  # fmt: skip
    robot.speed(math.nan)
    robot.speed(3.0)
    assert calls == [("stop", None), ("speedL", 0.6)]


def test_deploy_with_a_nan_and_spikes_sends_only_safe_commands_and_stops(tmp_path):
    cfg = comanip.compose(
        ["agent=fixed_nom", "human=parametric", "id=4", "robot=sim", "deploy.duration=3",
         "deploy.watchdog=0.25", "sensor.glitches=[[0.4,nan],[1.0,1e6],[1.1,1e6],[1.2,-1e6]]"]
    )  # fmt: skip
    report = deploy(cfg, tmp_path)
    assert report["stop_reason"] == "shield stop: force out of range"
    assert report["ticks"] == round(1.0 / 0.008) + 1  # stopped on the first spike's tick
    assert report["commands"]["all_finite"]
    assert report["commands"]["max_abs"] <= float(cfg.robot.max_speed)
    saved = json.loads((tmp_path / "deploy.json").read_text())
    assert saved["shield"]["stop_reason"] == "force out of range"
    assert saved["shield"]["faults"] >= 1  # the NaN was seen, held and counted


def test_deploy_refuses_to_run_without_the_shield(tmp_path):
    from comanip.config import ConfigError

    cfg = comanip.compose(["agent=fixed_nom", "human=parametric", "robot=sim", "safety=off"])
    with pytest.raises(ConfigError, match="safety.enabled"):
        deploy(cfg, tmp_path)
    assert not (tmp_path / "deploy.json").exists()
