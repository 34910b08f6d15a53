"""A grid of evaluations in one run: controllers x IDs x people x fault levels (x the training
seeds of the learned agent), with bootstrap intervals, the thesis' figures and a report.

``python -m comanip.evaluate`` runs a grid whenever ``eval.controllers`` is set, e.g.
``experiment=thesis_comparison`` (Fig. 4.7, 4.8, 5.1 and ``report.md``) or
``experiment=robustness`` (cost and success against the fault level).

Every cell is evaluated on the same episode seeds (``seed + eval.seed_offset``, never used in
training), so controllers are compared episode by episode. The artifacts (intent estimator,
learned person, reward scalers) are resolved once from the config and shared by every cell;
the DDQN agent of each (ID, training seed) is trained against the learned person on demand
(the cache) unless ``agent.checkpoint`` names one (``{id}`` and ``{seed}`` are filled in).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from comanip.agents.policies import AnnAgentConfig, DDQNAgentConfig, FixedAgentConfig
from comanip.config import CONTROLLERS, FaultsConfig, derive
from comanip.episodes.analysis import normalized_profile
from comanip.episodes.rollout import measure, run_episodes
from comanip.humans.cvae import CVAEHumanConfig
from comanip.humans.parametric import ParametricHumanConfig
from comanip.progress import Progress
from comanip.reporting.comparison import draw
from comanip.sim.metrics import METRICS, SCALED
from comanip.sim.task import zone_width
from comanip.stages.resolve import prepare, resolve_agent_checkpoint
from comanip.utils import atomic_write, csv_text, write_json

log = logging.getLogger(__name__)
ORDER = CONTROLLERS
SUMMARY = ("success", "effort", "jerk", "F_ave", "v_ave", "movement_time", "overshoot",
           *SCALED, "shield_clips", "shield_faults")  # fmt: skip


# --------------------------------------------------------------------------- cells
def artifacts(cfg: DictConfig, say=print) -> dict[str, str]:
    """Explicit paths of what every cell shares, resolved (built if needed) once. Every cell
    runs the intent estimator (a fixed gain simply ignores it)."""
    trains = "ddqn" in cfg.eval.controllers and (
        cfg.agent.kind != "ddqn" or cfg.agent.checkpoint in ("auto", "none")
    )  # the learned agent is trained against the learned person
    person = "cvae" in cfg.eval.humans or trains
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
    h = cfg.human.copy() if cfg.human.kind == "cvae" else OmegaConf.structured(CVAEHumanConfig())
    if checkpoint is not None:
        h.checkpoint = checkpoint
    return h


def _ann_intent(cfg) -> DictConfig:
    """The configured estimator's settings (and checkpoint), switched on."""
    intent = cfg.intent.copy()
    intent.kind = "ann"
    return intent


def _human(cfg, name: str, arts: dict):
    if name == "cvae":
        return _cvae_human(cfg, arts["human"]), cfg.panel
    panel = cfg.panel.copy()
    if name == "heldout":
        panel.seed = int(cfg.panel.seed) + int(cfg.fidelity.heldout_offset)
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


def training_config(cell: DictConfig, arts: dict, train_seed: int) -> DictConfig:
    """The agent of a cell is trained against the learned person, without faults."""
    return derive(cell, human=_cvae_human(cell, arts["human"]), seed=int(train_seed),
                  faults=FaultsConfig())  # fmt: skip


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
    """Evaluate every cell; returns {rows, episodes, profiles} and writes the outputs."""
    from comanip.agents.policies import make_policy

    run_dir = Path(run_dir)
    arts = artifacts(cfg, say=say)
    seed = int(cfg.seed) + int(cfg.eval.seed_offset)
    episodes, profiles = [], {}
    cells = grid(cfg)
    for c, human, fid, level, s in Progress(cells, desc="cells", disable=None):
        cell = cell_config(cfg, arts, c, human, fid, level, s if s is not None else 0)
        policy = None
        if c == "ddqn":
            if cell.agent.checkpoint == "auto":
                path = resolve_agent_checkpoint(training_config(cell, arts, s), say=say)
                cell.agent.checkpoint = str(path)
            policy = make_policy(cell)
        eps = run_episodes(cell, int(cfg.eval.episodes), seed=seed, policy=policy)
        per = measure(cell, eps)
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
    return {"rows": rows, "episodes": episodes, "profiles": profiles, "artifacts": arts}


# --------------------------------------------------------------------------- statistics
def bootstrap_ci(values: np.ndarray, seeds: np.ndarray, n: int, confidence: float,
                 rng: np.random.Generator) -> tuple[float, float]:  # fmt: skip
    """Percentile interval of the mean, resampling training seeds and then episodes within
    each (the two sources of variation of a learned controller)."""
    keep = ~np.isnan(values)
    values, seeds = values[keep], seeds[keep]
    if values.size < 2:
        return float("nan"), float("nan")
    groups = [values[seeds == s] for s in np.unique(seeds)]
    k = len(groups)
    # sums of a resample of each group, drawn independently for every (bootstrap, slot)
    sums = np.stack([g[rng.integers(g.size, size=(n, k, g.size))].sum(-1) for g in groups])
    sizes = np.array([g.size for g in groups])
    picked = rng.integers(k, size=(n, k))  # the training seeds of each bootstrap sample
    total = sums[picked, np.arange(n)[:, None], np.arange(k)[None, :]].sum(1)
    means = total / sizes[picked].sum(1)
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(means, [alpha, 1.0 - alpha])
    return float(lo), float(hi)


def _cells(episodes: list[dict]) -> dict[tuple, list[dict]]:
    out: dict[tuple, list[dict]] = {}
    for e in episodes:
        out.setdefault((e["controller"], e["human"], e["id"], e["fault_level"]), []).append(e)
    return out


def summary_rows(episodes: list[dict], n_boot: int, confidence: float, seed: int) -> list[dict]:
    """One row per cell with every training seed pooled (``train_seed`` = "all" for the
    learned agent), plus one row per training seed; intervals by bootstrap."""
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
                lo, hi = bootstrap_ci(vals, tseeds, n_boot, confidence, rng)
                row[f"{name}_lo"], row[f"{name}_hi"] = lo, hi
            rows.append(row)
    return rows


def paired(episodes: list[dict], a: str, b: str, key: str, n_boot: int, confidence: float,
           seed: int) -> list[dict]:  # fmt: skip
    """Per (human, id, level): mean over episodes of a - b on the same episode seeds (every
    training seed of ``a`` against the one run of ``b``), with a bootstrap interval."""
    rng = np.random.default_rng(seed + 1)
    cells = _cells(episodes)
    out = []
    for (c, human, fid, level), members in cells.items():
        if c != a or (b, human, fid, level) not in cells:
            continue
        base = {e["episode"]: e[key] for e in cells[(b, human, fid, level)]}
        diffs = np.array([e[key] - base[e["episode"]] for e in members], dtype=float)
        tseeds = np.array([e["train_seed"] for e in members])
        lo, hi = bootstrap_ci(diffs, tseeds, n_boot, confidence, rng)
        out.append({"human": human, "id": fid, "fault_level": level, "a": a, "b": b, "key": key,
                    "mean": float(np.nanmean(diffs)), "lo": lo, "hi": hi,
                    "pairs": int(np.isfinite(diffs).sum())})  # fmt: skip
    return out


# --------------------------------------------------------------------------- claims
def _verdict(holds: bool, clear: bool) -> str:
    """``holds``: the point estimates say so; ``clear``: so do the 95 % intervals."""
    return "reproduced" if holds and clear else "inconclusive" if holds else "not reproduced"


def _parks_less(cs: dict[str, dict], others: list[str]) -> str:
    """The cost has no term for the task: say so when ANN+DDQN parks less often, its rate
    more than 5 points below the interval of the most reliable other controller (with three
    training seeds its own interval is too wide to ask for separation)."""
    best = max(others, key=lambda c: cs[c].get("success_rate", float("nan")))
    ddqn, rival = cs["ddqn"], cs[best]
    if not ddqn.get("success_rate", 1.0) < rival.get("success_rate_lo", float("nan")) - 0.05:
        return ""
    return (
        f"; but ANN+DDQN parks in {ddqn['success_rate']:.0%} of episodes, {best} in "
        f"{rival['success_rate']:.0%}: the cost averages the chunks of a cart left standing"
    )


def claims(rows: list[dict], pairs: list[dict]) -> list[dict]:
    """The thesis' claims, checked per (human, id) on the pooled rows at fault level 0 (or
    the lowest level of the grid). A claim is *reproduced* when the means say so and the
    intervals separate (bootstrap intervals of the rows, or the paired ANN+DDQN - ANN-only
    interval), *inconclusive* when only the means say so, else *not reproduced*."""
    pooled = [r for r in rows if r["train_seed"] in ("", "all")]
    level = min(r["fault_level"] for r in pooled)
    by: dict[tuple, dict[str, dict]] = {}
    for r in pooled:
        if r["fault_level"] == level:
            by.setdefault((r["human"], r["id"]), {})[r["controller"]] = r
    cost_pairs = {(p["human"], p["id"]): p for p in pairs
                  if p["key"] == "cost" and p["fault_level"] == level}  # fmt: skip
    out = []

    def line(human, fid, claim, verdict, detail):
        out.append({"human": human, "id": fid, "claim": claim, "verdict": verdict,
                    "reproduced": verdict == "reproduced", "detail": detail})  # fmt: skip

    for (human, fid), cs in sorted(by.items()):
        listed = [c for c in ORDER if c in cs]
        fixed = [c for c in listed if c.startswith("fixed_")]
        adaptive = [c for c in ("ann", "ddqn") if c in cs]
        if "ddqn" in cs and len(cs) > 1:
            others = [c for c in listed if c != "ddqn"]
            holds = all(cs["ddqn"]["cost"] < cs[c]["cost"] for c in others)
            pair = cost_pairs.get((human, fid))
            clear = all(cs["ddqn"]["cost_hi"] < cs[c]["cost_lo"] for c in others if c != "ann")
            if "ann" in cs:  # against ANN-only, the paired interval (episode by episode)
                clear = clear and pair is not None and pair["hi"] < 0
            line(human, fid, "ANN+DDQN has the lowest total cost", _verdict(holds, clear),
                 ", ".join(f"{c} {cs[c]['cost']:.4f}" for c in listed)
                 + _parks_less(cs, others))  # fmt: skip
        if adaptive and fixed:
            holds = max(cs[c]["effort"] for c in adaptive) < min(cs[c]["effort"] for c in fixed)
            clear = max(cs[c]["effort_hi"] for c in adaptive) < min(
                cs[c]["effort_lo"] for c in fixed
            )
            line(human, fid, "adaptive controllers need the least effort",
                 _verdict(holds, clear),
                 ", ".join(f"{c} {cs[c]['effort']:.2f} J" for c in listed))  # fmt: skip
        if {"fixed_min", "fixed_nom"} <= set(cs) and len(cs) > 2:
            rest = [c for c in listed if c not in ("fixed_min", "fixed_nom")]
            two = ("fixed_min", "fixed_nom")
            holds = max(cs[c]["jerk"] for c in two) < min(cs[c]["jerk"] for c in rest)
            clear = max(cs[c]["jerk_hi"] for c in two) < min(cs[c]["jerk_lo"] for c in rest)
            line(human, fid, "fixed min/nom give the least jerk", _verdict(holds, clear),
                 ", ".join(f"{c} {cs[c]['jerk']:.3g}" for c in listed))  # fmt: skip
    for human in sorted({h for h, _ in cost_pairs}):
        d4, d6 = cost_pairs.get((human, 4)), cost_pairs.get((human, 6))
        if d4 and d6:  # the advantage is -(ddqn - ann); at ID 6 it must exceed ID 4's
            line(human, "4 vs 6", "the advantage of ANN+DDQN over ANN-only grows at ID 6",
                 _verdict(d6["mean"] < d4["mean"], d6["hi"] < d4["lo"]),
                 f"cost ddqn - ann: ID 4 {d4['mean']:+.4f} [{d4['lo']:+.4f}, {d4['hi']:+.4f}], "
                 f"ID 6 {d6['mean']:+.4f} [{d6['lo']:+.4f}, {d6['hi']:+.4f}]")  # fmt: skip
    return out


# --------------------------------------------------------------------------- outputs
ROW_COLUMNS = ["controller", "human", "id", "fault_level", "train_seed", "episodes"]


def write_grid(run_dir: Path, result: dict, cfg: DictConfig) -> dict:
    run_dir = Path(run_dir)
    rows, episodes = result["rows"], result["episodes"]
    n, conf = int(cfg.eval.bootstrap), float(cfg.eval.confidence)
    pairs = []
    if "ddqn" in cfg.eval.controllers and "ann" in cfg.eval.controllers:
        for key in ("cost", "effort_scaled", "jerk_scaled"):
            pairs += paired(episodes, "ddqn", "ann", key, n, conf, int(cfg.seed))
    found = claims(rows, pairs)
    write_json(run_dir / "metrics.json", {"rows": rows, "paired": pairs, "claims": found,
                                         "artifacts": result["artifacts"]})  # fmt: skip
    atomic_write(run_dir / "metrics.csv", lambda p: p.write_text(csv_text(rows)))
    cols = [*ROW_COLUMNS[:5], "episode", "subject", *METRICS, *SCALED, "shield_clips",
            "shield_faults", "shield_stops"]  # fmt: skip
    atomic_write(run_dir / "episodes.csv", lambda p: p.write_text(csv_text(episodes, cols)))
    figures = draw(result, run_dir)
    report(run_dir, rows, pairs, found, figures, cfg)
    return {"rows": rows, "paired": pairs, "claims": found, "figures": figures}


def _fmt(row: dict, key: str) -> str:
    m, lo, hi = row[key], row[f"{key}_lo"], row[f"{key}_hi"]
    if not np.isfinite(m):
        return "nan"
    return f"{m:.3g} [{lo:.3g}, {hi:.3g}]" if np.isfinite(lo) else f"{m:.3g}"


def report(run_dir: Path, rows, pairs, found, figures, cfg) -> Path:
    keys = ("cost", "effort_scaled", "jerk_scaled", "success_rate", "effort", "jerk", "F_ave",
            "movement_time")  # fmt: skip
    lines = ["# Controller comparison", "",
             f"{int(cfg.eval.episodes)} episodes per cell on seeds {int(cfg.seed)} + "
             f"{int(cfg.eval.seed_offset)} (never used in training); the learned agent over "
             f"training seeds {list(cfg.eval.train_seeds)}. Means with "
             f"{int(round(100 * float(cfg.eval.confidence)))} % bootstrap intervals (training "
             "seeds, then episodes). Cost = w P + (1 - w) J of the scaled chunk effort and jerk.",
             ""]  # fmt: skip
    lines += ["| " + " | ".join([*ROW_COLUMNS[:5], *keys]) + " |",
              "|" + "---|" * (5 + len(keys))]  # fmt: skip
    for r in rows:
        cells = [str(r[k]) for k in ROW_COLUMNS[:5]] + [_fmt(r, k) for k in keys]
        lines.append("| " + " | ".join(cells) + " |")
    if pairs:
        lines += ["", "## ANN+DDQN against ANN-only, paired by episode", "",
                  "| human | id | fault level | measure | ddqn - ann | interval | pairs |",
                  "|---|---|---|---|---:|---|---:|"]  # fmt: skip
        for p in pairs:
            lines.append(
                f"| {p['human']} | {p['id']} | {p['fault_level']} | {p['key']} | "
                f"{p['mean']:+.4f} | [{p['lo']:+.4f}, {p['hi']:+.4f}] | {p['pairs']} |"
            )
    if found:
        lines += ["", "## The thesis' claims, here", ""]
        for c in found:
            lines.append(
                f"- {c['human']}, ID {c['id']}: *{c['claim']}*: **{c['verdict']}** ({c['detail']})"
            )
    lines += ["", "## Figures", ""] + [f"![{f}]({f})" for f in figures]
    path = Path(run_dir) / "report.md"
    atomic_write(path, lambda p: p.write_text("\n".join(lines) + "\n"))
    return path
