"""The learned person where the agent acts: under adaptive gains, against the panel's people.

The C-VAE is fitted and first checked on fixed-gain trials (:mod:`comanip.stages.fit_human`);
layer two changes the gain every 40 ticks, so that check says little about the person an agent
trains with. Here every controller of ``CONTROLLERS`` (ANN-only; ANN with a uniformly random
multiplier each decision; a trained agent, when ``fidelity.agent`` names one) runs the same
episodes twice: with the learned person and with the synthetic people of a panel (the training
panel and the held-out one). Floors (docs/models.md, "Fidelity under adaptive gains"): F_ave,
completion time and effort within 20 %, jerk within 40 %, success within 3 points.

The recovery check starts the cart at rest just outside the zone (short of it, or past it as
after an overshoot) and asks whether the learned person parks within ``RECOVERY_LIMIT`` s.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from omegaconf import DictConfig

from comanip.agents.policies import AnnAgentConfig, DDQNAgentConfig, RandomPolicy, make_policy
from comanip.config import FITTS_IDS, derive
from comanip.episodes.rollout import measure, run_episodes
from comanip.humans.parametric import ParametricHumanConfig
from comanip.intent.estimator import switched_on
from comanip.progress import Progress
from comanip.reporting.human import fig_adaptive_fidelity
from comanip.sim.task import zone_width

CONTROLLERS = ("ann", "random", "ddqn")
# relative floors of the learned person's means against the panel's, and success in points
FLOORS = {"F_ave": 0.20, "completion_time": 0.20, "effort": 0.20, "jerk": 0.40}
SUCCESS_POINTS = 0.03
ROUNDING = 1e-9  # shares of episodes are compared to their floors up to float rounding
RECOVERY_LIMIT = 5.0  # s from the start until parked (the hold included)
RECOVERY_MIN = 0.95  # share of episodes that must park within it
# where a recovery starts, in half zone widths from the target: just short of the zone, and
# just past it (an overshoot)
RECOVERY_STARTS = {"short": -1.5, "overshoot": 1.5}
# stretches of a trial (s) whose mean gain, force and velocity the report gives beside the
# floors: where the learned person and the panel's people part (reach, braking, parking)
PHASES = ((0.0, 1.0), (1.0, 2.0), (2.0, 4.0))
PHASE_SIGNALS = ("G_H", "F_h", "v")


def _policy(cfg: DictConfig, controller: str, seed: int):
    """ANN-only's constant multiplier, a random multiplier per decision, or the agent."""
    if controller == "random":
        return RandomPolicy(len(cfg.env.multipliers), seed)
    return make_policy(cfg)


def _controller_config(cfg: DictConfig, controller: str, fitts_id: int) -> DictConfig | None:
    """``cfg`` (the learned person, estimator and scalers resolved) at ``fitts_id`` with the
    estimator on and the controller's agent section; None for ``ddqn`` when
    ``fidelity.agent`` names none."""
    cfg = derive(cfg, intent=switched_on(cfg.intent))  # every controller reads the intent
    if controller != "ddqn":
        return derive(cfg, agent=AnnAgentConfig(), id=int(fitts_id))
    path = str(cfg.fidelity.agent)
    if path in ("", "none"):
        return None
    agent = cfg.agent.copy() if cfg.agent.kind == "ddqn" else DDQNAgentConfig()
    out = derive(cfg, agent=agent, id=int(fitts_id))
    out.agent.checkpoint = path.format(id=int(fitts_id))
    return out


def _panel_people(cfg: DictConfig, panel_seed: int) -> DictConfig:
    panel = cfg.panel.copy()
    panel.seed = int(panel_seed)
    return derive(cfg, human=ParametricHumanConfig(), panel=panel)


def _means(per: list[dict]) -> dict[str, float]:
    keys = (*FLOORS, "success")
    return {k: float(np.nanmean([m[k] for m in per])) for k in keys}


def phases(eps, dt: float) -> dict:
    """Per signal of ``PHASE_SIGNALS``, its mean over each stretch of ``PHASES`` (the mean
    over episodes of each episode's mean there; episodes over by then do not count), and the
    mean number of zone re-entries a trial (``overshoot`` counts them)."""
    out: dict = {}
    for key in PHASE_SIGNALS:
        traces = [eps.trace(i, key) for i in range(eps.count)]
        out[key] = [_stretch_mean(traces, int(round(a / dt)), int(round(b / dt)))
                    for a, b in PHASES]  # fmt: skip
    return out


def _stretch_mean(traces: list[np.ndarray], start: int, stop: int) -> float:
    means = [float(t[start:stop].mean()) for t in traces if len(t) > start]
    return float(np.mean(means)) if means else float("nan")


def compare(learned: dict[str, float], people: dict[str, float]) -> dict:
    """The learned person's means against the panel's, each floor checked."""
    row: dict = {}
    for k, floor in FLOORS.items():
        rel = (learned[k] - people[k]) / people[k]
        row[k] = {"learned": learned[k], "panel": people[k], "rel_error": rel,
                  "within": bool(abs(rel) <= floor)}  # fmt: skip
    gap = learned["success"] - people["success"]
    row["success"] = {"learned": learned["success"], "panel": people["success"],
                      "gap_points": gap,  # 0.97 - 1.0 is 3.0000000000000027 points: within
                      "within": bool(abs(gap) <= SUCCESS_POINTS + ROUNDING)}  # fmt: skip
    row["all_within"] = all(v["within"] for v in row.values() if isinstance(v, dict))
    return row


def under_adaptive_gains(cfg: DictConfig, panels: dict[str, int], episodes: int,
                         progress: bool = True, ids=FITTS_IDS,
                         controllers=CONTROLLERS) -> list[dict]:  # fmt: skip
    """One row per (panel, ID, controller): the learned person (``cfg.human``, resolved) and
    the panel's people under the same controller on the same episode seeds."""
    seed = int(cfg.seed)
    rows = []
    cells = [(name, fid, c) for name in panels for fid in ids for c in controllers]
    for name, fid, controller in Progress(cells, desc="adaptive fidelity",
                                          disable=None if progress else True):  # fmt: skip
        base = _controller_config(cfg, controller, fid)
        if base is None:
            continue
        means, stretches = {}, {}
        for who, sim_cfg in (("learned", base), ("panel", _panel_people(base, panels[name]))):
            eps = run_episodes(sim_cfg, episodes, seed=seed, policy=_policy(sim_cfg, controller,
                                                                            seed))  # fmt: skip
            per = measure(sim_cfg, eps)
            means[who] = _means(per)
            stretches[who] = {**phases(eps, float(cfg.plant.dt)),
                              "overshoot": float(np.mean([m["overshoot"] for m in per]))}
        rows.append({"panel": name, "panel_seed": panels[name], "id": fid,
                     "controller": controller, **compare(means["learned"], means["panel"]),
                     "phases": {"seconds": [list(p) for p in PHASES], **stretches}})
    return rows


def recovery(cfg: DictConfig, episodes: int) -> list[dict]:
    """Per (ID, start): the share of episodes in which the learned person (ANN-only) parks
    within ``RECOVERY_LIMIT`` s from a cart at rest just outside the zone."""
    rows = []
    for fid in FITTS_IDS:
        base = _controller_config(cfg, "ann", fid)
        base.task.time_limit = RECOVERY_LIMIT
        D, W = float(cfg.task.D), zone_width(float(cfg.task.D), fid)
        for name, halves in RECOVERY_STARTS.items():
            x0 = D + halves * W / 2
            eps = run_episodes(base, episodes, seed=int(cfg.seed), policy=make_policy(base),
                               reset={"x0": np.full(episodes, x0, dtype=np.float32)})
            per = measure(base, eps)
            parked = float(np.mean([m["success"] for m in per]))
            rows.append({"id": fid, "start": name, "x0": x0, "parked": parked,
                         "within": bool(parked >= RECOVERY_MIN - ROUNDING)})  # fmt: skip
    return rows


def report(cfg: DictConfig, out_dir: Path | None = None, progress: bool = True) -> dict:
    """Both checks on the prepared config's learned person: the training panel and the
    held-out panel (``panel.seed + fidelity.heldout_offset``)."""
    f = cfg.fidelity
    panels = {"training": int(cfg.panel.seed),
              "heldout": int(cfg.panel.seed) + int(f.heldout_offset)}  # fmt: skip
    rows = under_adaptive_gains(cfg, panels, int(f.adaptive_episodes), progress)
    rec = recovery(cfg, int(f.recovery_episodes))
    if out_dir is not None:
        fig_adaptive_fidelity(rows, FLOORS, Path(out_dir) / "fig_fidelity_adaptive.png")
    return {"floors": {**FLOORS, "success_points": SUCCESS_POINTS}, "cells": rows,
            "all_within": all(r["all_within"] for r in rows), "recovery": rec,
            "recovery_within": all(r["within"] for r in rec)}  # fmt: skip
