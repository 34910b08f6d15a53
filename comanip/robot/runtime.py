"""The real-time controller: one tick at batch 1, in NumPy, with no training code at run time.

    ctrl = Controller.from_run_dir("outputs/train/...")       # or .from_checkpoints(cfg)
    ctrl.export("controller.npz")                              # weights + spec, no pickle
    ctrl = Controller.from_export("controller.npz")            # NumPy only
    ctrl.reset()
    G_H, v_ref, stop = ctrl.step(F_h, v)                       # every 8 ms

``step(F_h, v)`` takes this tick's force reading and the velocity of the last completed tick
and returns the gain for this tick, the admittance's velocity command
``v_ref = G_H K / (tau s + 1) F_h`` (ZOH, as the simulator) and the shield's stop flag. As in
the simulator, the gain is decided on what was known before this tick: the intent window, the
agent's observation and the shield take the previous force with this velocity; every
``decision_ticks`` the agent picks K_HII's multiplier; the estimator gives K_HII; the schedule
integrates it; the shield filters the gain (the rules of :mod:`comanip.sim.safety`; the env and
this runtime agree to 1e-6, a test).

Why NumPy: the networks are small (a 5 x 50 MLP, a [200, 500, 200, 100] MLP), so a tick is a
few matrix-vector products; NumPy avoids torch's per-call dispatch (measured in
``benchmarks/runtime_latency.py``) and the export (``.npz`` of float64 arrays and a JSON spec)
loads with ``allow_pickle=False`` anywhere NumPy runs.
"""

from __future__ import annotations

import json
import math
import zipfile
from pathlib import Path

import numpy as np

from comanip.errors import UserError

FORMAT = "comanip-runtime/1"


def _mlp(x: np.ndarray, layers: list[tuple[np.ndarray, np.ndarray]], act) -> np.ndarray:
    for k, (W, b) in enumerate(layers):
        x = W @ x + b
        if k < len(layers) - 1:
            x = act(x)
    return x


STOP_REASONS = ("", "velocity limit", "force out of range", "sensor fault", "command limit")
VELOCITY, FORCE, SENSOR, COMMAND = 1, 2, 3, 4  # as comanip.sim.safety


class ExportError(UserError):
    """A runtime export (or spec) that cannot be trusted on a robot; the message says why."""


def _good(x: float, limit: float) -> bool:
    return math.isfinite(x) and abs(x) <= limit


class Controller:
    """The intent estimator, the agent, the schedule, the shield and the admittance."""

    def __init__(self, spec: dict, arrays: dict[str, np.ndarray]):
        check_spec(spec, arrays)
        self.spec = spec
        self.arrays = {k: np.asarray(v, dtype=np.float64) for k, v in arrays.items()}
        s = spec
        self.dt = float(s["dt"])
        self.decision_ticks = int(s["decision_ticks"])
        self.obs_ticks = int(s["obs_ticks"])
        self.multipliers = [float(m) for m in s["multipliers"]]
        self.agent = str(s["agent"])  # fixed | ann | ddqn
        self.window = int(s["intent_window"]) if s["intent"] else 0
        self.intent_layers = self._layers("intent") if s["intent"] else []
        self.q_layers = self._layers("q") if self.agent == "ddqn" else []
        self.slope = float(s.get("leaky_slope", 0.01))
        self.reset()

    def _layers(self, prefix: str) -> list[tuple[np.ndarray, np.ndarray]]:
        n = int(self.spec[f"{prefix}_layers"])
        return [(self.arrays[f"{prefix}/W{k}"], self.arrays[f"{prefix}/b{k}"]) for k in range(n)]

    # ------------------------------------------------------------------ state
    def reset(self, G0: float | None = None) -> None:
        """Back at rest; ``G0`` (default ``G_nom``) must be a finite gain in [G_min, G_max]."""
        s = self.spec
        if G0 is not None and not (_is_number(G0) and s["G_min"] <= G0 <= s["G_max"]):
            raise ValueError(f"reset: G0 must be a gain in [G_min, G_max] = [{s['G_min']}, "
                             f"{s['G_max']}], got {G0!r}")  # fmt: skip
        fixed = s.get("G_fixed")
        self.G0 = float(fixed if fixed is not None else (G0 if G0 is not None else s["G_nom"]))
        self.k = 0
        self.I = 0.0
        self.G = self.G0
        self.K = 0.0
        self.multiplier = 1.0
        self.win = np.zeros((max(self.window, 1), 2))  # (v, F_h), newest last
        self.obs = np.zeros((self.obs_ticks, 4))  # (v, F_h, G_H, K_HII)
        self.obs[:, 2] = self.G0
        self.adm = 0.0
        self.stop = False
        self.stop_reason = ""
        self.F_prev = 0.0  # the force reading of the last tick (at rest before the first)
        self.F_adm = 0.0  # the last good force sample (what entered the admittance)
        self.v_good = 0.0  # the last good velocity sample
        self.fault_run = 0
        self.clips = self.faults = self.stops = 0

    # ------------------------------------------------------------------ one tick
    def step(self, F_h: float, v: float) -> tuple[float, float, bool]:
        """(G_H, v_ref, stop) for this tick; v_ref is finite and within the shield's
        ``v_limit`` whatever ``F_h`` and ``v`` are (NaN, inf, spikes)."""
        F_h, v = _as_float(F_h), _as_float(v)
        L = self.spec["shield"]
        F_last = self.F_prev
        if _good(v, L["velocity_range"]):
            self.v_good = v
        if self.k > 0:  # the sample of the last completed tick (bad samples: the last good)
            self.win = np.roll(self.win, -1, axis=0)
            self.win[-1] = (self.v_good, self.F_adm)
            self.obs = np.roll(self.obs, -1, axis=0)
            self.obs[-1] = (self.v_good, self.F_adm, self.G, self.K)
        if self.k % self.decision_ticks == 0:
            self.multiplier = self._decide()
        self.K = self._intent()
        G_des = self._schedule()
        self.G = self._shield(G_des, F_last, v)
        v_ref = self._admittance(self.G * self._admit(F_h))
        self.F_prev = F_h
        self.k += 1
        return self.G, v_ref, self.stop

    def _latch(self, breach: bool, reason: int) -> None:
        if breach and not self.stop:
            self.stops += 1
            self.stop_reason = STOP_REASONS[reason]
        self.stop = self.stop or breach

    def _decide(self) -> float:
        if self.agent != "ddqn":
            return 1.0
        a = self.arrays
        x = (self.obs.reshape(-1) - a["q/loc"]) / a["q/scale"]
        q = _mlp(x, self.q_layers, lambda h: np.maximum(h, 0.0))
        return self.multipliers[int(np.argmax(q))]

    def _intent(self) -> float:
        if not self.intent_layers:
            return 0.0
        a = self.arrays
        z = ((self.win - a["intent/mean"]) / a["intent/std"]).reshape(-1)
        logits = _mlp(z, self.intent_layers, lambda h: np.where(h > 0, h, self.slope * h))
        p = np.exp(logits - logits.max())
        p /= p.sum()
        return float(p[0] - p[1])  # P(accelerate) - P(decelerate)

    def _schedule(self) -> float:
        s = self.spec
        if s.get("G_fixed") is not None:
            return float(s["G_fixed"])
        K = 0.0 if not math.isfinite(self.K) else min(1.0, max(-1.0, self.K))
        self.I = min(s["I_lim"], max(-s["I_lim"], self.I + s["c"] * self.multiplier * K * self.dt))
        sig = 1.0 / (1.0 + math.exp(-(self.I * s["alpha"] + s["beta"])))
        return s["G_min"] + (s["G_max"] - s["G_min"]) * sig

    def _shield(self, G_des: float, F: float, v: float) -> float:
        s, L = self.spec, self.spec["shield"]
        if not L["enabled"]:
            return G_des
        G_prev = self.G
        fault = not (_good(F, L["force_range"]) and _good(v, L["velocity_range"]))
        if fault:
            step = L["fault_ramp"] * self.dt
            G = G_prev + min(step, max(-step, s["G_nom"] - G_prev))
        else:
            G = G_des if math.isfinite(G_des) else G_prev
        G = min(s["G_max"], max(s["G_min"], G))
        rate = L["rate_limit"] * self.dt
        G = min(G_prev + rate, max(G_prev - rate, G))
        if L["passivity_rate"] > 0 and (fault or abs(v) > L["v_moving"]):
            G = max(G, G_prev * math.exp(-L["passivity_rate"] * self.dt))
        self._latch(not fault and abs(v) > L["v_limit"], VELOCITY)
        self.fault_run = self.fault_run + 1 if fault else 0
        self._latch(self.fault_run > L["max_fault_ticks"], SENSOR)
        self.clips += int((not fault and abs(G - G_des) > 1e-6) or not math.isfinite(G_des))
        self.faults += int(fault)
        return G

    def _admit(self, F: float) -> float:
        """The force that may enter the admittance: a bad sample is replaced by the last good
        one; a finite force beyond ``force_range`` also latches a stop."""
        L = self.spec["shield"]
        if _good(F, L["force_range"]):
            self.F_adm = F
        elif math.isfinite(F) and L["enabled"]:
            self._latch(True, FORCE)
        return self.F_adm

    def _admittance(self, u: float) -> float:
        a, b, c, d = self.spec["admittance"]
        L = self.spec["shield"]
        v_ref = c * self.adm + d * u
        self.adm = a * self.adm + b * u
        bad = not math.isfinite(v_ref)
        self._latch(bad or (L["enabled"] and abs(v_ref) > L["v_limit"]), COMMAND)
        if self.stop:
            v_ref, self.adm = 0.0, 0.0
        return v_ref

    # ------------------------------------------------------------------ export
    def export(self, path: str | Path) -> Path:
        """``.npz`` of the weights and the spec (as a JSON string): no pickle to load."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp.npz")
        if not self.spec["shield"]["enabled"]:
            raise ExportError("export: a controller without its shield cannot be exported "
                              "(safety.enabled=true)")  # fmt: skip
        spec = json.dumps({"format": FORMAT, **self.spec})
        np.savez(tmp, __spec__=np.array(spec), **self.arrays)
        tmp.replace(path)
        return path

    @classmethod
    def from_export(cls, path: str | Path, expect: dict | None = None) -> Controller:
        """Load an export (NumPy only, no pickle). ``expect``: a spec built from the config
        the robot runs under (``comanip.robot.export.reference_spec``); the export's plant must be
        that plant and its shield no looser than that config's."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                spec = json.loads(str(data["__spec__"]))
                arrays = {k: data[k] for k in data.files if k != "__spec__"}
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as err:
            raise ExportError(f"deploy.controller: {path} is not a readable runtime export "
                              f"({type(err).__name__})") from None  # fmt: skip
        if not isinstance(spec, dict) or spec.pop("format", None) != FORMAT:
            raise ExportError(f"deploy.controller: {path} is not a comanip runtime export")
        try:
            ctrl = cls(spec, arrays)
        except ExportError as err:
            raise ExportError(f"deploy.controller: {path}: {err}") from None
        if not spec["shield"]["enabled"]:
            raise ExportError(f"deploy.controller: {path} has its shield switched off")
        if expect is not None:
            check_against(spec, expect, path)
        return ctrl

    # ------------------------------------------------------------------ from training
    @classmethod
    def from_checkpoints(cls, cfg, intent: str | Path | None = None,
                         agent: str | Path | None = None) -> Controller:  # fmt: skip
        """From a composed config and its checkpoints (``auto`` paths resolve via the cache)."""
        from comanip.robot.export import build_spec

        spec, arrays = build_spec(cfg, intent=intent, agent=agent)
        return cls(spec, arrays)

    @classmethod
    def from_run_dir(cls, run_dir: str | Path) -> Controller:
        """A training run's dir: its ``.hydra/config.yaml`` and ``checkpoints/final.pt``."""
        from omegaconf import OmegaConf

        run_dir = Path(run_dir)
        cfg = OmegaConf.load(run_dir / ".hydra" / "config.yaml")
        return cls.from_checkpoints(cfg, agent=run_dir / "checkpoints" / "final.pt")


# --------------------------------------------------------------------------- spec checks
SPEC_NUMBERS = ("dt", "G_min", "G_nom", "G_max", "c", "alpha", "I_lim", "beta")
SHIELD_NUMBERS = ("rate_limit", "passivity_rate", "v_moving", "v_limit", "force_range",
                  "velocity_range", "fault_ramp", "max_fault_ticks")  # fmt: skip
# shield limits an export may only tighten: larger is looser, except for these
TIGHTER_IS_LARGER = ("passivity_rate",)


def _is_number(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _as_float(x) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan  # an unreadable sample is a bad sample


def check_spec(spec: dict, arrays: dict[str, np.ndarray]) -> None:
    """Refuse a spec or weights that could command the robot outside the plant's bounds."""
    try:
        nums = {k: spec[k] for k in SPEC_NUMBERS}
        shield = spec["shield"]
        limits = {k: shield[k] for k in SHIELD_NUMBERS}
        adm = list(spec["admittance"])
    except (KeyError, TypeError) as err:
        raise ExportError(f"spec: missing {err}") from None
    bad = [k for k, v in {**nums, **limits}.items() if not _is_number(v)]
    bad += ["admittance"] if len(adm) != 4 or not all(_is_number(a) for a in adm) else []
    if bad:
        raise ExportError(f"spec: {', '.join(bad)} must be finite numbers")
    if not 0 < nums["G_min"] < nums["G_nom"] < nums["G_max"]:
        raise ExportError("spec: needs 0 < G_min < G_nom < G_max")
    if any(shield.get(k) != nums[k] for k in ("G_min", "G_nom", "G_max")):
        raise ExportError("spec: the shield's gain bounds differ from the controller's")
    fixed = spec.get("G_fixed")
    if fixed is not None and not (_is_number(fixed) and nums["G_min"] <= fixed <= nums["G_max"]):
        raise ExportError("spec: G_fixed must be in [G_min, G_max]")
    if any(limits[k] <= 0 for k in ("rate_limit", "v_limit", "force_range", "velocity_range")):
        raise ExportError("spec: the shield's limits must be > 0")
    for name, value in arrays.items():
        if not np.isfinite(np.asarray(value, dtype=np.float64)).all():
            raise ExportError(f"spec: weights {name} are not finite")


def check_against(spec: dict, expect: dict, where) -> None:
    """The export's plant must be the configured one and its shield no looser."""
    diffs = [k for k in ("dt", "G_min", "G_nom", "G_max")
             if not math.isclose(spec[k], expect[k], rel_tol=1e-9)]  # fmt: skip
    if not np.allclose(spec["admittance"], expect["admittance"], rtol=1e-9, atol=0):
        diffs.append("admittance")
    for k in SHIELD_NUMBERS:
        got, want = spec["shield"][k], expect["shield"][k]
        looser = got < want if k in TIGHTER_IS_LARGER else got > want
        if looser and not math.isclose(got, want, rel_tol=1e-9):
            diffs.append(f"shield.{k} ({got} vs {want})")
    if diffs:
        raise ExportError(f"deploy.controller: {where} does not fit this robot's config: "
                          + ", ".join(diffs))  # fmt: skip
