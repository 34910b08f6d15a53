"""Metrics, one module for analysis, reward and evaluation (docs/models.md, Metrics).

Per episode: success (held in the zone), effort P = sum |F_h v| dt, jerk J = sum (d2v/dt2)^2 dt
on the low-passed velocity, F_ave and v_ave over [t_i, t_f] (t_i: v first above 2 % of its
peak; t_f: the cart first reaches the zone), movement time t_f - t_i, overshoots (zone
re-entries after first leaving it); from t_i, the completion time (until parked: the hold
complete; an unparked trial counts at the time limit, and as unparked in ``success``) and the
time to the zone (the first entry: the movement time); and the movement time's two phases, the
transport (from t_i until the cart is within the last ``APPROACH_FRACTION`` of the reach) and
the approach (from there to the zone), with the effort from the approach on. The env
accumulates effort and jerk tick by tick with :class:`JerkMeter`, the same recursion as
:func:`jerk` on a whole trace.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import numpy as np
import torch
from scipy import signal, stats

METRICS = ("success", "effort", "jerk", "F_ave", "v_ave", "movement_time", "completion_time",
           "time_to_zone", "overshoot")  # fmt: skip
# through the Pareto analysis' scalers: per trial (the primary cost, as the thesis' Fig. 4.6
# and 4.8) and the mean over the reward's 40-tick chunks (what the agent is trained on)
SCALED = ("effort_scaled", "jerk_scaled", "cost_trial", "effort_scaled_chunk",
          "jerk_scaled_chunk", "cost_chunk")  # fmt: skip
ONSET_FRACTION = 0.02  # t_i: v first exceeds 2 % of the trial's peak velocity
# the approach: the last tenth of the reach, where the panel's subjects differ most in time at
# ID 6 and spend little effort doing so (docs/results.md, session 38)
APPROACH_FRACTION = 0.1


def lowpass_alpha(cutoff: float, dt: float) -> float:
    """Coefficient of the first-order low-pass y += alpha (u - y) at cutoff (Hz)."""
    wc = 2.0 * math.pi * cutoff
    return dt * wc / (1.0 + dt * wc)


class JerkMeter:
    """Streaming jerk: low-pass v, second difference, square, integrate. Batched ``[B]``."""

    def __init__(self, batch: int, dt: float, cutoff: float, dtype=torch.float32):
        self.dt = dt
        self.alpha = lowpass_alpha(cutoff, dt)
        self.state = torch.zeros(3, batch, dtype=dtype)  # v_f now, one and two ticks back

    def reset(self, mask: torch.Tensor) -> None:
        self.state[:, mask] = 0.0

    def step(self, v: torch.Tensor) -> torch.Tensor:
        """Jerk increment of this tick (d2v/dt2)^2 dt."""
        vf = self.state[0] + self.alpha * (v - self.state[0])
        d2 = (vf - 2.0 * self.state[0] + self.state[1]) / (self.dt * self.dt)
        self.state = torch.stack((vf, self.state[0], self.state[1]))
        return d2 * d2 * self.dt


def effort(F_h: np.ndarray, v: np.ndarray, dt: float) -> float:
    return float(np.sum(np.abs(F_h * v)) * dt)


def jerk(v: np.ndarray, dt: float, cutoff: float) -> float:
    """Trace version of :class:`JerkMeter` (the cart is at rest before the first sample)."""
    a = lowpass_alpha(cutoff, dt)
    vf = signal.lfilter([a], [1.0, -(1.0 - a)], np.asarray(v, dtype=np.float64))
    d2 = np.diff(np.concatenate(([0.0, 0.0], vf)), 2) / (dt * dt)
    return float(np.sum(d2 * d2) * dt)


def zone_entries(x: np.ndarray, D: float, W: float) -> np.ndarray:
    inside = np.abs(np.asarray(x) - D) <= 0.5 * W
    prev = np.concatenate(([False], inside[:-1]))
    return np.flatnonzero(inside & ~prev)


def parked_tick(mask: np.ndarray, hold_ticks: int) -> int | None:
    """Index of the tick that completes the first run of ``hold_ticks`` in the zone."""
    run = 0
    for k, m in enumerate(mask):
        run = run + 1 if m else 0
        if run >= hold_ticks:
            return k
    return None


def episode_metrics(
    x: np.ndarray,
    v: np.ndarray,
    F_h: np.ndarray,
    *,
    D: float,
    W: float,
    dt: float,
    hold_ticks: int,
    jerk_cutoff: float,
    time_limit: float | None = None,
) -> dict[str, float]:
    """All per-episode metrics of one trial given its traces (length = the trial's ticks).
    ``time_limit`` is the completion time of an unparked trial (default: its duration)."""
    x, v, F_h = (np.asarray(a, dtype=np.float64) for a in (x, v, F_h))
    speed = np.abs(v)
    peak = float(speed.max()) if speed.size else 0.0
    moving = np.flatnonzero(speed > ONSET_FRACTION * peak) if peak > 0 else np.array([], int)
    t_i = int(moving[0]) if moving.size else 0
    entries = zone_entries(x, D, W)
    reached = entries.size > 0
    t_f = int(entries[0]) if reached else len(x) - 1
    t_f = max(t_f, t_i)
    seg = slice(t_i, t_f + 1)
    inside = np.abs(x - D) <= 0.5 * W
    parked = parked_tick(inside, hold_ticks)
    limit = len(x) * dt if time_limit is None else float(time_limit)
    near = np.flatnonzero(D - x <= APPROACH_FRACTION * D)  # (a start inside it: no transport)
    t_n = min(max(int(near[0]), t_i), t_f) if near.size and reached else t_f
    return {
        "success": float(parked is not None),
        "effort": effort(F_h, v, dt),
        "jerk": jerk(v, dt, jerk_cutoff),
        "F_ave": float(np.mean(np.abs(F_h[seg]))),
        "v_ave": float(np.mean(speed[seg])),
        "movement_time": (t_f - t_i) * dt if reached else float("nan"),
        "completion_time": (parked - t_i + 1) * dt if parked is not None else limit,
        "time_to_zone": (t_f - t_i) * dt if reached else float("nan"),
        "overshoot": float(max(entries.size - 1, 0)),
        "transport_time": (t_n - t_i) * dt if reached else float("nan"),
        "approach_time": (t_f - t_n) * dt if reached else float("nan"),
        "approach_effort": effort(F_h[t_n:], v[t_n:], dt) if reached else float("nan"),
        "peak_force": float(np.max(np.abs(F_h))) if F_h.size else 0.0,
        "peak_speed": peak,
        "duration": len(x) * dt,
    }


def gain_shape(
    G: np.ndarray,
    v: np.ndarray,
    x: np.ndarray,
    *,
    D: float,
    W: float,
    G_min: float,
    G_nom: float,
    G_max: float,
    near: float = 0.8,
    tol: float = 0.02,
) -> dict[str, bool]:
    """Does a G_H profile have the thesis' Fig. 2.2 shape? Starts at G_nom, rises above it
    while the cart accelerates (before the velocity peak), comes close to G_max (within
    ``1 - near`` of the way from G_nom), and falls below G_nom before the cart is parked (its
    last entry into the zone)."""
    G = np.asarray(G, dtype=np.float64)
    if G.size == 0:
        return {"starts_nominal": False, "rises_accelerating": False, "near_max": False,
                "below_nominal_before_parked": False, "all": False}  # fmt: skip
    peak_v = int(np.argmax(np.abs(v)))
    entries = zone_entries(x, D, W)
    parked = int(entries[-1]) if entries.size else len(G)
    peak_g = int(np.argmax(G))
    out = {
        "starts_nominal": bool(abs(G[0] - G_nom) <= tol * (G_max - G_min)),
        "rises_accelerating": bool(G[: peak_v + 1].max() > G_nom + tol * (G_max - G_min)),
        "near_max": bool(G.max() >= G_nom + near * (G_max - G_nom)),
        "below_nominal_before_parked": bool(
            peak_g < parked and G[peak_g:parked].min(initial=np.inf) < G_nom
        ),
    }
    out["all"] = all(out.values())
    return out


def mean_ci(values: Iterable[float], confidence: float = 0.95) -> tuple[float, float]:
    """Mean and the half-width of its t-interval; NaNs (e.g. never reached) are dropped."""
    a = np.asarray([v for v in values if not math.isnan(v)], dtype=np.float64)
    if a.size == 0:
        return float("nan"), float("nan")
    if a.size == 1:
        return float(a[0]), float("nan")
    half = stats.t.ppf(0.5 + confidence / 2.0, a.size - 1) * a.std(ddof=1) / math.sqrt(a.size)
    return float(a.mean()), float(half)


def summarize(
    episodes: list[Mapping[str, float]], confidence: float = 0.95, metrics: Iterable[str] = METRICS
) -> dict[str, float]:
    """Means and ``<metric>_ci95``-style half-widths over episodes."""
    out: dict[str, float] = {"episodes": len(episodes)}
    tag = f"ci{int(round(confidence * 100))}"
    for m in metrics:
        mean, half = mean_ci((e[m] for e in episodes), confidence)
        key = "success_rate" if m == "success" else m
        out[key] = mean
        out[f"{key}_{tag}"] = half
    return out


def fitts_fit(ids: Iterable[float], movement_times: Iterable[float]) -> dict[str, float]:
    """Least-squares MT = a + b ID over trials (NaN times are dropped)."""
    ids = np.asarray(list(ids), dtype=np.float64)
    mt = np.asarray(list(movement_times), dtype=np.float64)
    keep = ~np.isnan(mt)
    ids, mt = ids[keep], mt[keep]
    if np.unique(ids).size < 2:
        raise ValueError("a Fitts fit needs trials at two or more IDs")
    b, a = np.polyfit(ids, mt, 1)
    pred = a + b * ids
    ss_res = float(np.sum((mt - pred) ** 2))
    ss_tot = float(np.sum((mt - mt.mean()) ** 2))
    return {"a": float(a), "b": float(b), "r2": 1.0 - ss_res / ss_tot if ss_tot > 0 else 1.0}
