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
integrates it; the shield filters the gain (the rules of :mod:`comanip.safety`; the env and
this runtime agree to 1e-6, a test).

Why NumPy: the networks are small (a 5 x 50 MLP, a [200, 500, 200, 100] MLP), so a tick is a
few matrix-vector products; NumPy avoids torch's per-call dispatch (measured in
``benchmarks/runtime_latency.py``) and the export (``.npz`` of float64 arrays and a JSON spec)
loads with ``allow_pickle=False`` anywhere NumPy runs.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

FORMAT = "comanip-runtime/1"


def _mlp(x: np.ndarray, layers: list[tuple[np.ndarray, np.ndarray]], act) -> np.ndarray:
    for k, (W, b) in enumerate(layers):
        x = W @ x + b
        if k < len(layers) - 1:
            x = act(x)
    return x


class Controller:
    """The intent estimator, the agent, the schedule, the shield and the admittance."""

    def __init__(self, spec: dict, arrays: dict[str, np.ndarray]):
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
        s = self.spec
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
        self.F_prev = 0.0  # the force reading of the last tick (at rest before the first)
        self.clips = self.faults = self.stops = 0

    # ------------------------------------------------------------------ one tick
    def step(self, F_h: float, v: float) -> tuple[float, float, bool]:
        F_last = self.F_prev
        if self.k > 0:  # the sample of the last completed tick
            self.win = np.roll(self.win, -1, axis=0)
            self.win[-1] = (v, F_last)
            self.obs = np.roll(self.obs, -1, axis=0)
            self.obs[-1] = (v, F_last, self.G, self.K)
        if self.k % self.decision_ticks == 0:
            self.multiplier = self._decide()
        self.K = self._intent()
        G_des = self._schedule()
        self.G = self._shield(G_des, F_last, v)
        v_ref = self._admittance(self.G * F_h)
        self.F_prev = F_h
        self.k += 1
        return self.G, v_ref, self.stop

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
        fault = (
            not (math.isfinite(F) and math.isfinite(v))
            or abs(F) > L["force_range"]
            or abs(v) > L["velocity_range"]
        )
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
        if not fault and abs(v) > L["v_limit"]:
            self.stops += int(not self.stop)
            self.stop = True
        self.clips += int((not fault and abs(G - G_des) > 1e-6) or not math.isfinite(G_des))
        self.faults += int(fault)
        return G

    def _admittance(self, u: float) -> float:
        a, b, c, d = self.spec["admittance"]
        v_ref = c * self.adm + d * u
        self.adm = a * self.adm + b * u
        if self.stop:
            v_ref, self.adm = 0.0, 0.0
        return v_ref

    # ------------------------------------------------------------------ export
    def export(self, path: str | Path) -> Path:
        """``.npz`` of the weights and the spec (as a JSON string): no pickle to load."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp.npz")
        spec = json.dumps({"format": FORMAT, **self.spec})
        np.savez(tmp, __spec__=np.array(spec), **self.arrays)
        tmp.replace(path)
        return path

    @classmethod
    def from_export(cls, path: str | Path) -> Controller:
        with np.load(Path(path), allow_pickle=False) as data:
            spec = json.loads(str(data["__spec__"]))
            if spec.pop("format", None) != FORMAT:
                raise ValueError(f"{path} is not a comanip runtime export")
            arrays = {k: data[k] for k in data.files if k != "__spec__"}
        return cls(spec, arrays)

    # ------------------------------------------------------------------ from training
    @classmethod
    def from_checkpoints(cls, cfg, intent: str | Path | None = None,
                         agent: str | Path | None = None) -> Controller:  # fmt: skip
        """From a composed config and its checkpoints (``auto`` paths resolve via the cache)."""
        from comanip.runtime_build import build_spec

        spec, arrays = build_spec(cfg, intent=intent, agent=agent)
        return cls(spec, arrays)

    @classmethod
    def from_run_dir(cls, run_dir: str | Path) -> Controller:
        """A training run's dir: its ``.hydra/config.yaml`` and ``checkpoints/final.pt``."""
        from omegaconf import OmegaConf

        run_dir = Path(run_dir)
        cfg = OmegaConf.load(run_dir / ".hydra" / "config.yaml")
        return cls.from_checkpoints(cfg, agent=run_dir / "checkpoints" / "final.pt")
