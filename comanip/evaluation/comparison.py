"""A grid of evaluations in one run: controllers x IDs x people x fault levels (x the training
seeds of the learned agent), with seed-level and bootstrap intervals
(:mod:`comanip.evaluation.statistics`), the thesis' claims with the completion rule
(:mod:`comanip.evaluation.claims`), its figures and a report.

``python -m comanip.evaluate`` runs a grid whenever ``eval.controllers`` is set, e.g.
``experiment=thesis_comparison`` (Fig. 4.7, 4.8, 5.1, per-seed results, learning curves,
``report.md`` and ``claims.json``) or ``experiment=robustness`` (cost and success against the
fault level).

Every cell is evaluated on the same episode seeds (``seed + eval.seed_offset``, never used in
training or validation), so controllers are compared episode by episode. The artifacts (intent
estimator, learned person, reward scalers) are resolved once from the config and shared by
every cell; the DDQN agent of each (ID, training seed) is trained against the learned person
on demand (the cache; its ``agent.select`` checkpoint, by default the policy its training
picked on the validation people) unless ``agent.checkpoint`` names one (``{id}`` and
``{seed}`` are filled in).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import json
import logging
import multiprocessing
import os
import signal
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from comanip.agents.policies import AnnAgentConfig, DDQNAgentConfig, FixedAgentConfig, make_policy
from comanip.artifacts.scalers import make_reward
from comanip.config import CONTROLLERS, FaultsConfig, derive
from comanip.episodes.analysis import normalized_profile
from comanip.episodes.rollout import measure, run_episodes, scoring_config
from comanip.evaluation.claims import (
    CLAIM_COLUMNS,
    MAX_SUCCESS_GAP,
    MIN_SUCCESS,
    check,
    growth,
    summarize,
)
from comanip.evaluation.statistics import (
    bootstrap_ci,
    difference,
    paired_stats,
    per_seed_means,
    t_interval,
)
from comanip.humans.cvae import CVAEHumanConfig, cvae_part, learned
from comanip.humans.parametric import ParametricHumanConfig
from comanip.humans.population import PopulationHumanConfig
from comanip.intent.estimator import switched_on
from comanip.progress import Progress
from comanip.reporting.comparison import draw
from comanip.sim.metrics import METRICS, SCALED
from comanip.sim.task import zone_width
from comanip.stages.resolve import agent_is_cached, prepare, resolve_agent_checkpoint
from comanip.utils import atomic_write, csv_text, write_json

log = logging.getLogger(__name__)
ORDER = CONTROLLERS
SUMMARY = ("success", "effort", "jerk", "F_ave", "v_ave", "completion_time", "time_to_zone",
           "overshoot", *SCALED, "shield_clips", "shield_faults")  # fmt: skip


# --------------------------------------------------------------------------- cells
def artifacts(cfg: DictConfig, say=print) -> dict[str, str]:
    """Explicit paths of what every cell shares, resolved (built if needed) once. Every cell
    runs the intent estimator (a fixed gain simply ignores it)."""
    trains = "ddqn" in cfg.eval.controllers and (
        cfg.agent.kind != "ddqn" or cfg.agent.checkpoint in ("auto", "none")
    )  # the learned agent is trained against eval.train_human
    learned_people = ("cvae", "population")
    person = any(h in learned_people for h in cfg.eval.humans) or (
        trains and cfg.eval.train_human in learned_people
    )
    base = derive(cfg, human=_cvae_human(cfg), intent=_ann_intent(cfg),
                  agent=AnnAgentConfig())  # fmt: skip
    ready = prepare(base, skip=("agent",) if person else ("agent", "human"), say=say)
    out = {"pareto": str(ready.reward.scalers), "intent": str(ready.intent.checkpoint)}
    if person:
        out["human"] = str(ready.human.checkpoint)
    return out


def _cvae_human(cfg, checkpoint: str | None = None) -> DictConfig:
    """The configured learned person's settings (the schema's defaults if another person is
    configured), with ``checkpoint`` if given."""
    h = cvae_part(cfg.human) if learned(cfg) else OmegaConf.structured(CVAEHumanConfig())
    if checkpoint is not None:
        h.checkpoint = checkpoint
    return h


def _ann_intent(cfg) -> DictConfig:
    """The configured estimator's settings (and checkpoint), switched on."""
    return switched_on(cfg.intent)


def _population(cfg, checkpoint: str) -> DictConfig:
    """The configured population (the schema's defaults if another person is configured),
    its learned member the grid's C-VAE."""
    mix = cfg.human if cfg.human.kind == "population" else PopulationHumanConfig()
    weight = {"cvae_weight": float(mix.cvae_weight)}
    fields = {**OmegaConf.to_container(_cvae_human(cfg, checkpoint)), **weight}
    return OmegaConf.merge(OmegaConf.structured(PopulationHumanConfig),
                           {k: v for k, v in fields.items() if k != "kind"})  # fmt: skip


def _human(cfg, name: str, arts: dict):
    if name == "cvae":
        return _cvae_human(cfg, arts["human"]), cfg.panel
    if name == "population":  # the learned person and the training panel's people
        return _population(cfg, arts["human"]), cfg.panel
    panel = cfg.panel.copy()
    if name == "heldout":
        panel.seed = int(cfg.panel.seed) + int(cfg.fidelity.heldout_offset)
    if name == "validation":  # the people training picks best.pt on (another seed of episodes)
        panel.seed = int(cfg.panel.seed) + int(cfg.train.validation_offset)
    h = (
        cfg.human
        if cfg.human.kind == "parametric"
        else OmegaConf.structured(ParametricHumanConfig())
    )
    return h, panel


def _agent(cfg, controller: str, fid: int, train_seed: int):
    if controller.startswith("fixed_"):
        return FixedAgentConfig(gain=controller[6:])
    if controller == "ann":
        return AnnAgentConfig()
    a = OmegaConf.to_container(cfg.agent) if cfg.agent.kind == "ddqn" else {}
    a = {**OmegaConf.to_container(OmegaConf.structured(DDQNAgentConfig())), **a}
    ckpt = str(a.get("checkpoint", "auto"))
    a["checkpoint"] = "auto" if ckpt == "none" else ckpt.format(id=fid, seed=train_seed)
    return OmegaConf.merge(OmegaConf.structured(DDQNAgentConfig), a)


def cell_config(cfg, arts, controller: str, human: str, fid: int, level: float,
                train_seed: int) -> DictConfig:  # fmt: skip
    h, panel = _human(cfg, human, arts)
    intent = _ann_intent(cfg)
    intent.checkpoint = arts.get("intent", "auto")
    reward = cfg.reward.copy()
    reward.scalers = arts["pareto"]
    faults = cfg.faults.copy()
    faults.level = float(level)
    return derive(cfg, agent=_agent(cfg, controller, fid, train_seed), human=h, panel=panel,
                  id=int(fid), intent=intent, reward=reward, faults=faults)  # fmt: skip


def training_config(cfg: DictConfig, arts: dict, fid: int, train_seed: int) -> DictConfig:
    """The learned agent of (ID, training seed), one for every cell of the grid whatever its
    person or fault level: trained against ``eval.train_human`` (the learned person by
    default) without faults, its validation people drawn from the configured panel (not from
    a cell's, e.g. the held-out one)."""
    cell = cell_config(cfg, arts, "ddqn", str(cfg.eval.train_human), fid, 0.0, train_seed)
    return derive(cell, seed=int(train_seed), faults=FaultsConfig())


# --------------------------------------------------------------------------- the grid
def grid(cfg: DictConfig) -> list[tuple]:
    e = cfg.eval
    ids = list(e.ids) or [int(cfg.id)]
    humans = list(e.humans) or [str(cfg.human.kind)]
    f = cfg.faults
    active = any(float(f[k]) > 0 for k in ("force_noise", "force_bias", "delay", "drop",
                                            "velocity_noise", "v_saturation"))  # fmt: skip
    levels = list(e.fault_levels) or [float(f.level) if active else 0.0]
    cells = []
    for human in humans:
        for fid in ids:
            for level in levels:
                for c in [c for c in ORDER if c in e.controllers]:
                    for s in list(e.train_seeds) if c == "ddqn" else [None]:
                        cells.append((c, human, int(fid), float(level), s))
    return cells


def run_grid(cfg: DictConfig, run_dir: Path, say=print) -> dict:
    """Evaluate every cell; returns {rows, episodes, profiles, training, ...} (the outputs are
    written by :func:`write_grid`)."""
    run_dir = Path(run_dir)
    start = time.perf_counter()
    arts = artifacts(cfg, say=say)
    seed = int(cfg.seed) + int(cfg.eval.seed_offset)
    episodes, profiles, training = [], {}, {}
    cells = grid(cfg)
    train_missing(cfg, arts, cells, say)
    for c, human, fid, level, s in Progress(cells, desc="cells", disable=None):
        cell = cell_config(cfg, arts, c, human, fid, level, s if s is not None else 0)
        policy = None
        if c == "ddqn":
            if cell.agent.checkpoint == "auto":
                path = resolve_agent_checkpoint(training_config(cfg, arts, fid, s), say=say)
                cell.agent.checkpoint = str(path)
            policy = make_policy(cell)
            training[f"id{fid}-seed{s}"] = trained(Path(cell.agent.checkpoint), fid, s)
        eps = run_episodes(cell, int(cfg.eval.episodes), seed=seed, policy=policy)
        per = measure(scoring_config(cell), eps)
        D, W = float(cfg.task.D), zone_width(float(cfg.task.D), fid)
        key = (c, human, fid, level)
        for i, m in enumerate(per):
            m.update(controller=c, human=human, id=fid, fault_level=level,
                     train_seed=-1 if s is None else int(s), episode=i)  # fmt: skip
            prof = normalized_profile({k: eps.trace(i, k) for k in ("x", "v", "F_h", "G_H")},
                                      D, W, keys=("F_h", "v", "G_H"))  # fmt: skip
            profiles.setdefault(key, []).append(prof)
        episodes.extend(per)
    rows = summary_rows(episodes, int(cfg.eval.bootstrap), float(cfg.eval.confidence),
                        int(cfg.seed))  # fmt: skip
    w = make_reward(scoring_config(cell_config(cfg, arts, "ann", "heldout", int(cells[0][2]),
                                               0.0, 0))).w  # fmt: skip
    return {"rows": rows, "episodes": episodes, "profiles": profiles, "artifacts": arts,
            "training": training, "w": w, "wall_time_s": time.perf_counter() - start}  # fmt: skip


def train_missing(cfg: DictConfig, arts: dict, cells: list[tuple], say=print) -> None:
    """Train the grid's agents that the cache lacks, ``eval.train_jobs`` at a time, each in a
    spawned process with cores / jobs torch threads (on 2 cores, two 1-thread trainings side
    by side finish sooner than two 2-thread ones in a row: docs/performance.md). With one job
    (or one agent missing) nothing happens here: the cells train on demand, in this process.
    Each job trains through the cache's own path (keys, locks), so the result is the same
    artifact whoever trains it."""
    jobs = int(cfg.eval.train_jobs)
    wanted = {}
    for c, human, fid, level, s in cells:
        cell = cell_config(cfg, arts, c, human, fid, level, s if s is not None else 0)
        if c == "ddqn" and cell.agent.checkpoint == "auto":
            wanted[(fid, s)] = training_config(cfg, arts, fid, s)
    missing = [t for t in wanted.values() if not agent_is_cached(t, say=say)]
    if jobs <= 1 or len(missing) <= 1:
        return
    threads = max(1, (os.cpu_count() or 1) // jobs)
    say(f"comanip: training {len(missing)} agents, {jobs} at a time ({threads} torch threads "
        "each)")  # fmt: skip
    context = multiprocessing.get_context("spawn")  # a fresh interpreter: no forked torch state
    pool = ProcessPoolExecutor(jobs, mp_context=context, initializer=_worker,
                               initargs=(threads,))  # fmt: skip
    try:
        for path in pool.map(_train_cached, missing):
            say(f"comanip: trained {path}")
    except BaseException:  # Ctrl-C, SIGTERM, a failed job: no training is left running
        for process in multiprocessing.active_children():  # the pool's workers
            process.terminate()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown()


def _worker(threads: int) -> None:
    """A training worker: its torch threads, and (Linux) ended with its parent, however the
    parent ends (even SIGKILL), so no orphan keeps training."""
    torch.set_num_threads(threads)
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
        if os.getppid() == 1:  # the parent died before prctl took effect
            os._exit(1)


PR_SET_PDEATHSIG = 1  # prctl option: the signal this process gets when its parent dies


def _train_cached(cfg: DictConfig) -> str:
    quiet = cfg.copy()
    quiet.train.progress = False  # side-by-side progress bars would overwrite each other
    return str(resolve_agent_checkpoint(quiet))


def trained(checkpoint: Path, fid: int, seed: int) -> dict:
    """What the training run of an agent recorded (its run dir holds the checkpoints):
    wall time, the selected evaluation and the validation curve; empty if it kept none."""
    metrics = checkpoint.parent.parent / "train_metrics.json"
    if not metrics.is_file():
        return {"id": fid, "seed": seed, "checkpoint": str(checkpoint)}
    t = json.loads(metrics.read_text())
    sel = t.get("selection", {})
    return {"id": fid, "seed": seed, "checkpoint": str(checkpoint),
            "wall_time_s": t.get("wall_time_s"), "episodes": t.get("episodes"),
            "best": sel.get("best"), "curve": sel.get("curve", [])}  # fmt: skip


# --------------------------------------------------------------------------- statistics
def _cells(episodes: list[dict]) -> dict[tuple, list[dict]]:
    out: dict[tuple, list[dict]] = {}
    for e in episodes:
        out.setdefault((e["controller"], e["human"], e["id"], e["fault_level"]), []).append(e)
    return out


def summary_rows(episodes: list[dict], n_boot: int, confidence: float, seed: int) -> list[dict]:
    """One row per cell with every training seed pooled (``train_seed`` = "all" for the
    learned agent), plus one row per training seed; intervals by the hierarchical bootstrap,
    and for the pooled learned agent the seed-level t-interval (``<key>_seed_lo/hi``)."""
    rng = np.random.default_rng(seed)
    rows = []
    for (c, human, fid, level), members in _cells(episodes).items():
        seeds = sorted({e["train_seed"] for e in members})
        parts = [("all" if c == "ddqn" else "", members)]
        if c == "ddqn" and len(seeds) > 1:
            parts += [(str(s), [e for e in members if e["train_seed"] == s]) for s in seeds]
        for tag, sel in parts:
            row = {"controller": c, "human": human, "id": fid, "fault_level": level,
                   "train_seed": tag, "episodes": len(sel)}  # fmt: skip
            tseeds = np.array([e["train_seed"] for e in sel])
            for k in SUMMARY:
                vals = np.array([e.get(k, np.nan) for e in sel], dtype=float)
                name = "success_rate" if k == "success" else k
                row[name] = float(np.nanmean(vals)) if np.isfinite(vals).any() else float("nan")
                row[f"{name}_lo"], row[f"{name}_hi"] = bootstrap_ci(vals, tseeds, n_boot,
                                                                    confidence, rng)  # fmt: skip
                if tag == "all":
                    means = np.array(list(per_seed_means(vals, tseeds).values()))
                    row[f"{name}_seed_lo"], row[f"{name}_seed_hi"] = t_interval(means, confidence)
            row["jerk_share"] = jerk_share(row)
            rows.append(row)
    return rows


def jerk_share(row: dict) -> float:
    """The fraction of the mean cost_trial that is jerk: (1 - w) J_s / (w P_s + (1 - w) J_s),
    from the row's means (w is recovered from them; NaN if the cost is 0)."""
    P, J, cost = row.get("effort_scaled"), row.get("jerk_scaled"), row.get("cost_trial")
    if not all(np.isfinite(v) for v in (P, J, cost)) or cost == 0 or P == J:
        return float("nan")
    w = (cost - J) / (P - J)  # cost = w P + (1 - w) J
    return float((1.0 - w) * J / cost)


PAIRED = ("cost_trial", "cost_chunk", "effort_scaled", "jerk_scaled", "effort", "jerk",
          "completion_time")  # fmt: skip


def all_pairs(episodes: list[dict], n_boot: int, confidence: float, seed: int) -> dict:
    """Paired statistics of every ordered (controller, comparator) pair, per (person, ID, fault
    level): ``{(human, id, level, a, b, measure): stats}``."""
    rng = np.random.default_rng(seed + 1)
    cells = _cells(episodes)
    out = {}
    for (a, human, fid, level), members in cells.items():
        for (b, h2, f2, l2), base in cells.items():
            if (h2, f2, l2) != (human, fid, level) or a == b:
                continue
            for key in PAIRED:
                out[(human, fid, level, a, b, key)] = paired_stats(members, base, key, n_boot,
                                                                   confidence, rng)  # fmt: skip
    return out


def paired(pairs: dict, a: str, b: str) -> list[dict]:
    """The ``a - b`` rows of ``all_pairs`` as a list (the report's paired table)."""
    return [{"human": h, "id": f, "fault_level": lv, "a": a, "b": b, **p}
            for (h, f, lv, x, y, _), p in pairs.items() if (x, y) == (a, b)]  # fmt: skip


# --------------------------------------------------------------------------- claims
def claims(rows: list[dict], pairs: dict, episodes: list[dict], n_boot: int, confidence: float,
           seed: int) -> list[dict]:  # fmt: skip
    """The thesis' claims at fault level 0 (or the grid's lowest), per person and ID, with the
    completion rule (:mod:`comanip.evaluation.claims`)."""
    pooled = [r for r in rows if r["train_seed"] in ("", "all")]
    level = min(r["fault_level"] for r in pooled)
    rates = {(r["human"], r["id"], r["controller"]): r["success_rate"]
             for r in pooled if r["fault_level"] == level}  # fmt: skip
    at_level = {(h, f, a, b, k): p for (h, f, lv, a, b, k), p in pairs.items() if lv == level}
    found = check(rates, at_level)
    rng = np.random.default_rng(seed + 2)
    cells = _cells(episodes)
    for human in sorted({h for h, _, _ in rates}):
        by_id = {}
        for fid in (4, 6):
            a, b = cells.get(("ddqn", human, fid, level)), cells.get(("ann", human, fid, level))
            if a and b:
                by_id[fid] = difference(a, b, "cost_trial")
        line = growth(human, by_id, rates, n_boot, confidence, rng)
        if line is not None:
            found.append(line)
    return found


# --------------------------------------------------------------------------- outputs
ROW_COLUMNS = ["controller", "human", "id", "fault_level", "train_seed", "episodes"]


def write_grid(run_dir: Path, result: dict, cfg: DictConfig) -> dict:
    run_dir = Path(run_dir)
    rows, episodes = result["rows"], result["episodes"]
    n, conf, seed = int(cfg.eval.bootstrap), float(cfg.eval.confidence), int(cfg.seed)
    pairs = all_pairs(episodes, n, conf, seed)
    found = claims(rows, pairs, episodes, n, conf, seed)
    vs_ann = paired(pairs, "ddqn", "ann")
    write_json(run_dir / "metrics.json", {"rows": rows, "paired": vs_ann, "claims": found,
                                         "artifacts": result["artifacts"],
                                         "wall_time_s": result.get("wall_time_s"),
                                         "training": result.get("training", {})})  # fmt: skip
    write_json(run_dir / "claims.json", [{k: c[k] for k in CLAIM_COLUMNS} for c in found])
    atomic_write(run_dir / "metrics.csv", lambda p: p.write_text(csv_text(rows)))
    cols = [*ROW_COLUMNS[:5], "episode", "subject", *METRICS, *SCALED, "shield_clips",
            "shield_faults", "shield_stops"]  # fmt: skip
    atomic_write(run_dir / "episodes.csv", lambda p: p.write_text(csv_text(episodes, cols)))
    figures = draw(result, run_dir, vs_ann)
    report(run_dir, rows, vs_ann, found, figures, cfg, result)
    return {"rows": rows, "paired": vs_ann, "claims": found, "figures": figures}


def _fmt(row: dict, key: str) -> str:
    m, lo, hi = row[key], row[f"{key}_lo"], row[f"{key}_hi"]
    if not np.isfinite(m):
        return "nan"
    return f"{m:.3g} [{lo:.3g}, {hi:.3g}]" if np.isfinite(lo) else f"{m:.3g}"


def _interval(lo, hi) -> str:
    return f"[{lo:+.4g}, {hi:+.4g}]" if lo is not None and np.isfinite(lo) else "-"


TABLE = ("success_rate", "cost_trial", "cost_chunk", "effort_scaled", "jerk_scaled", "effort",
         "jerk", "completion_time", "time_to_zone")  # fmt: skip


def report(run_dir: Path, rows, pairs, found, figures, cfg, result: dict) -> Path:
    w = result.get("w")
    lines = ["# Controller comparison", "",
             f"{int(cfg.eval.episodes)} episodes per cell on seeds {int(cfg.seed)} + "
             f"{int(cfg.eval.seed_offset)} (never used in training or validation); the learned "
             f"agent over training seeds {list(cfg.eval.train_seeds)}, each its "
             f"`agent.select={cfg.agent.select}` policy. Means with "
             f"{int(round(100 * float(cfg.eval.confidence)))} % hierarchical bootstrap intervals "
             "(training seeds, then episodes).", "",
             "**Costs.** `cost_trial` (primary, the thesis' chapter 4) = w P_s + (1 - w) J_s of "
             "the whole trial's effort P = sum |F_h v| dt and jerk J = sum (d2v/dt2)^2 dt, scaled "
             "by the Pareto analysis' per-trial scalers; `cost_chunk` = the same of the mean over "
             "the reward's 40-tick chunks (what the agent is trained on). Raw effort in J, jerk "
             "in m^2/s^5. **w is not the share of effort**: the `jerk share` column is the "
             "fraction of each mean cost_trial that is jerk.", "",
             "**Completion.** `completion_time`: from the movement's onset until parked (the "
             f"hold complete); an unparked episode counts at the time limit "
             f"({float(cfg.task.time_limit):g} s) and as a failure in `success_rate`. "
             "`time_to_zone`: until the first zone entry (the thesis' movement time).", ""]
    if w is not None:
        lines += [f"w = {w:g}.", ""]
    lines += _wall(result)
    keys = TABLE
    lines += ["| " + " | ".join([*ROW_COLUMNS[:5], *keys, "jerk share"]) + " |",
              "|" + "---|" * (6 + len(keys))]  # fmt: skip
    for r in rows:
        cells = [str(r[k]) for k in ROW_COLUMNS[:5]] + [_fmt(r, k) for k in keys]
        cells.append(f"{r['jerk_share']:.0%}" if np.isfinite(r["jerk_share"]) else "nan")
        lines.append("| " + " | ".join(cells) + " |")
    if pairs:
        lines += ["", "## ANN+DDQN against ANN-only, paired by episode", "",
                  "Mean of ddqn - ann over episodes (negative: ANN+DDQN lower), the hierarchical "
                  "bootstrap interval and the seed-level t-interval over the per-seed means "
                  "(what the verdicts use), and each training seed's mean.", "",
                  "| human | id | fault level | measure | ddqn - ann | bootstrap | seed-level | "
                  "per seed | pairs |", "|---|---|---|---|---:|---|---|---|---:|"]  # fmt: skip
        for p in pairs:
            seeds = ", ".join(f"{v:+.4g}" for v in p["per_seed"].values())
            lines.append(
                f"| {p['human']} | {p['id']} | {p['fault_level']} | {p['key']} | "
                f"{p['mean']:+.4g} | {_interval(p['lo'], p['hi'])} | "
                f"{_interval(p['seed_lo'], p['seed_hi'])} | {seeds} | {p['pairs']} |"
            )
    lines += _per_seed(rows, pairs, result.get("training", {}))
    if found:
        lines += ["", "## The thesis' claims, here", "",
                  f"Reproduced only if the estimate and its interval are below 0 *and* the "
                  f"controller parks in >= {MIN_SUCCESS:.0%} of episodes, at most "
                  f"{MAX_SUCCESS_GAP:.0%} below the comparator (`claims.json` holds every row).",
                  "", "| claim | person | id | controller vs comparator | measure | estimate | "
                  "interval used | success | verdict |", "|---|---|---|---|---|---:|---|---|---|"]
        for c in found:
            used = c["seed_ci95"] or c["ci95"]
            lines.append(
                f"| {c['claim']} | {c['person']} | {c['id']} | {c['controller']} vs "
                f"{c['comparator']} | {c['measure']} | {c['estimate']:+.4g} | "
                f"{_interval(*used)}{' (seeds)' if c['seed_ci95'] else ''} | "
                f"{c['success']:.0%} vs {c['comparator_success']:.0%} | **{c['verdict']}** |"
            )
        lines += ["", "In short:", ""]
        for s in summarize(found):
            lines.append(f"- {s['person']}, ID {s['id']}: *{s['claim']}*: "
                         f"{s['reproduced_rows']} of {s['rows']} comparisons reproduced "
                         f"({', '.join(s['verdicts'])})")  # fmt: skip
    lines += ["", "## Figures", ""] + [f"![{f}]({f})" for f in figures]
    path = Path(run_dir) / "report.md"
    atomic_write(path, lambda p: p.write_text("\n".join(lines) + "\n"))
    return path


def _per_seed(rows: list[dict], pairs: list[dict], training: dict) -> list[str]:
    """ANN+DDQN per training seed: cost, success, the paired difference to ANN-only and the
    validation evaluation its policy was picked at."""
    seeds = [r for r in rows if r["controller"] == "ddqn" and r["train_seed"] not in ("", "all")]
    if not seeds:
        return []
    diff = {(p["human"], p["id"], p["fault_level"]): p["per_seed"] for p in pairs
            if p["key"] == "cost_trial"}  # fmt: skip
    out = ["", "## ANN+DDQN per training seed", "",
           "| human | id | fault level | seed | cost_trial | success | ddqn - ann cost_trial | "
           "picked after (episodes) | validation cost_trial, success |",
           "|---|---|---|---|---:|---:|---:|---:|---|"]  # fmt: skip
    for r in seeds:
        d = diff.get((r["human"], r["id"], r["fault_level"]), {}).get(r["train_seed"])
        best = (training.get(f"id{r['id']}-seed{r['train_seed']}") or {}).get("best") or {}
        picked = best.get("episodes_trained", "-")
        val = (f"{best['cost_trial']:.4f}, {best['success']:.0%}" if best else "-")
        shown = f"{d:+.4f}" if d is not None else "-"
        out.append(f"| {r['human']} | {r['id']} | {r['fault_level']} | {r['train_seed']} | "
                   f"{r['cost_trial']:.4f} | {r['success_rate']:.0%} | {shown} | {picked} | "
                   f"{val} |")  # fmt: skip
    return out


def _wall(result: dict) -> list[str]:
    out = []
    if result.get("wall_time_s") is not None:
        out.append(f"Wall time of this evaluation: {result['wall_time_s'] / 60:.1f} min.")
    times = [t["wall_time_s"] for t in result.get("training", {}).values() if t.get("wall_time_s")]
    if times:
        out.append(f"Training of the {len(times)} agents (cached, or trained by this run): "
                   f"{sum(times) / 60:.1f} min of training wall time in all, "
                   f"{min(times) / 60:.1f}-{max(times) / 60:.1f} min each.")  # fmt: skip
    return [*out, ""] if out else []
