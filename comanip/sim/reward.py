"""The reward of layer two: per 40-tick chunk, r = -(w P_s + (1 - w) J_s) (thesis Eq. 2.6), of
the chunk's effort and jerk or (``running``) of their sums since the episode's start.

``Scalers`` map a chunk's effort (min-max) and jerk (quantile transform) to [0, 1]; they are
fitted by the Pareto analysis (:mod:`comanip.stages.pareto`) and read from its pareto.json by
:func:`comanip.artifacts.scalers.make_reward`. ``chunk_measures`` cuts a trial into the
reward's chunks with the env's own jerk filter, so analysis and reward measure alike.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from comanip.sim.metrics import lowpass_alpha


@dataclass
class Scalers:
    """Chunk effort min-max and chunk jerk quantile transform (uniform output)."""

    effort_min: float
    effort_max: float
    jerk_quantiles: list[float]  # the jerk at evenly spaced probabilities 0 .. 1

    def effort(self, P):
        span = max(self.effort_max - self.effort_min, 1e-12)
        return _clip01((P - self.effort_min) / span)

    def jerk(self, J):
        q = np.asarray(self.jerk_quantiles)
        levels = np.linspace(0.0, 1.0, q.size)
        if isinstance(J, torch.Tensor):
            xp = torch.as_tensor(q, dtype=J.dtype)
            return _interp_torch(J, xp, torch.as_tensor(levels, dtype=J.dtype))
        return np.interp(J, q, levels)

    def to_dict(self) -> dict:
        return {"effort_min": self.effort_min, "effort_max": self.effort_max,
                "jerk_quantiles": list(self.jerk_quantiles)}  # fmt: skip

    @classmethod
    def from_dict(cls, d: dict) -> Scalers:
        quantiles = [float(v) for v in d["jerk_quantiles"]]
        return cls(float(d["effort_min"]), float(d["effort_max"]), quantiles)


def _clip01(x):
    return x.clamp(0.0, 1.0) if isinstance(x, torch.Tensor) else np.clip(x, 0.0, 1.0)


def _interp_torch(x: torch.Tensor, xp: torch.Tensor, fp: torch.Tensor) -> torch.Tensor:
    """np.interp for tensors (xp increasing; flat outside)."""
    idx = torch.searchsorted(xp, x.contiguous()).clamp(1, len(xp) - 1)
    x0, x1 = xp[idx - 1], xp[idx]
    f0, f1 = fp[idx - 1], fp[idx]
    t = ((x - x0) / (x1 - x0).clamp_min(1e-30)).clamp(0.0, 1.0)
    return f0 + t * (f1 - f0)


def chunk_measures(v: np.ndarray, F_h: np.ndarray, dt: float, cutoff: float, chunk: int):
    """Effort and jerk of each ``chunk``-tick piece of a trial (the last piece may be shorter),
    with the same low-pass and differences as the env's streaming meter."""
    a = lowpass_alpha(cutoff, dt)
    vf = np.zeros_like(v, dtype=np.float64)
    prev = 0.0
    for k, value in enumerate(v):  # same recursion as the env, starting at rest
        prev = prev + a * (value - prev)
        vf[k] = prev
    d2 = np.diff(np.concatenate(([0.0, 0.0], vf)), 2) / (dt * dt)
    power = np.abs(F_h * v) * dt
    jerk_inc = d2 * d2 * dt
    n = int(np.ceil(len(v) / chunk))
    P = np.array([power[i * chunk : (i + 1) * chunk].sum() for i in range(n)])
    J = np.array([jerk_inc[i * chunk : (i + 1) * chunk].sum() for i in range(n)])
    return P, J


@dataclass
class Reward:
    """Per-chunk cost w P_s + (1 - w) J_s with P_s, J_s scaled to [0, 1] (the env's reward is
    its negative). Without scalers (``reward.scalers=none``) P and J are divided by fixed
    scales instead."""

    w: float
    scalers: Scalers | None
    effort_scale: float = 1.0
    jerk_scale: float = 1.0
    time_cost: float = 0.0  # per chunk before the episode ends, in the reward only
    unparked_penalty: float = 0.0  # once, when an episode times out unparked (reward only)
    # False: each chunk's own effort and jerk; True: the running sums since the episode's
    # start at the chunk's end (the other reading of the thesis' "cumulative sum after every
    # 40 steps"), scaled by scalers fitted on such running sums
    running: bool = False

    def scaled(self, P, J):
        if self.scalers is None:
            return P / self.effort_scale, J / self.jerk_scale
        return self.scalers.effort(P), self.scalers.jerk(J)

    def cost(self, P, J):
        return self.combine(*self.scaled(P, J))

    def combine(self, Ps, Js):
        """w P_s + (1 - w) J_s of already scaled effort and jerk (per chunk or their means)."""
        return self.w * Ps + (1.0 - self.w) * Js
