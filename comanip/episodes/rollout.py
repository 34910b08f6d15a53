"""The one evaluator: run episodes of any controller in the env, measure them, write the table.

``run_episodes`` simulates a batch of whole episodes (recording every tick); ``measure`` turns
the traces into per-episode metrics; ``summary_row`` aggregates them into one row per
(controller, human, id); ``write_outputs`` writes ``metrics.json``, ``metrics.csv``,
``episodes.csv`` and ``traces.npz`` into a run dir.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict

from comanip.agents.policies import controller_name, make_policy, reset_inputs
from comanip.artifacts.scalers import make_reward
from comanip.config import derive
from comanip.episodes.env import TRACE_KEYS, make_env
from comanip.progress import Progress
from comanip.sim.metrics import METRICS, SCALED, episode_metrics, gain_shape, summarize
from comanip.sim.reward import Reward, chunk_measures
from comanip.utils import atomic_write, csv_text, write_json

ROW_KEYS = ("controller", "human", "id", "episodes")
SHIELD = ("shield_clips", "shield_faults", "shield_stops")  # interventions per episode


@dataclass
class Episodes:
    """Whole recorded episodes: padded traces ``[E, T]`` plus per-episode facts ``[E]``."""

    traces: dict[str, np.ndarray]
    info: dict[str, np.ndarray]

    @property
    def count(self) -> int:
        return len(self.info["length"])

    def trace(self, i: int, key: str) -> np.ndarray:
        return self.traces[key][i, : int(self.info["length"][i])]

    @staticmethod
    def concat(parts: list[Episodes]) -> Episodes:
        width = max(p.traces["x"].shape[1] for p in parts)

        def pad(a: np.ndarray) -> np.ndarray:
            return np.pad(a, ((0, 0), (0, width - a.shape[1])))

        traces = {k: np.concatenate([pad(p.traces[k]) for p in parts]) for k in parts[0].traces}
        info = {k: np.concatenate([p.info[k] for p in parts]) for k in parts[0].info}
        return Episodes(traces, info)


def rollout(env, policy, reset: TensorDict | None = None, on_step=None) -> None:
    """Step every episode of ``env`` to its end (success or time limit), no auto-reset.

    ``on_step(finished)`` is called after each decision with the number of finished episodes.
    """
    td = env.reset(reset)
    for _ in range(env.max_steps):
        td = env.step(policy(td))["next"]
        finished = int(td["done"].sum())
        if on_step is not None:
            on_step(finished)
        if finished == env.n:
            break


def run_episodes(
    cfg: DictConfig,
    episodes: int,
    *,
    seed: int,
    batch: int | None = None,
    policy=None,
    reset: Mapping[str, torch.Tensor] | None = None,
    progress: bool = False,
    desc: str = "episodes",
) -> Episodes:
    """Simulate ``episodes`` whole episodes in batches of at most ``batch``.

    ``reset`` may give per-episode ``subject``, ``fitts_id``, ``G_fixed``, ``x0`` and
    ``noise_stream`` (length ``episodes``; a stream is an episode's index within its batch,
    so episodes that share one need ``batch`` >= ``episodes``); by default the subjects
    cycle through the person's (all of the panel's; the one C-VAE person's), the policy sets
    its own reset inputs (a fixed gain pins ``G_fixed``) and the rest follows cfg.
    """
    batch = int(batch or cfg.eval.batch)
    policy = policy if policy is not None else make_policy(cfg)
    parts = []
    starts = range(0, episodes, batch)
    bar = Progress(total=episodes, desc=desc, unit="episodes", disable=None if progress else True)
    for k, start in enumerate(starts):
        n = min(batch, episodes - start)
        env = make_env(cfg, batch_size=n, record=True, seed=seed + 7919 * k)
        chosen = {"subject": torch.arange(start, start + n) % env.human.n_subjects,
                  **reset_inputs(policy, n)}  # fmt: skip
        if reset is not None:
            chosen.update({key: torch.as_tensor(v)[start : start + n] for key, v in reset.items()})
        done_before = bar.n

        def advance(finished: int, base: int = done_before) -> None:
            bar.update(base + finished - bar.n)

        with torch.no_grad():
            rollout(env, policy, TensorDict(chosen, batch_size=[n]), on_step=advance)
        info = {key: val.numpy() for key, val in env.episode_info().items()}
        traces = {key: val.numpy().copy() for key, val in env.trace_arrays().items()}
        longest = int(info["length"].max())
        parts.append(Episodes({k_: v[:, :longest] for k_, v in traces.items()}, info))
    bar.close()
    return Episodes.concat(parts)


def measure(cfg: DictConfig, eps: Episodes) -> list[dict[str, float]]:
    """Per-episode metrics (docs/models.md, Metrics) from recorded traces: the primary cost
    ``cost_trial`` of the whole trial's effort and jerk through the trial scalers, and
    ``cost_chunk``, the mean over the reward's 40-tick chunks through the chunk scalers."""
    dt = float(cfg.plant.dt)
    hold_ticks = int(round(cfg.task.hold_time / dt))
    per_chunk, per_trial = make_reward(cfg, "chunk"), make_reward(cfg, "trial")
    chunk, cutoff = int(cfg.env.decision_ticks), float(cfg.env.jerk_cutoff)
    D, limit = float(cfg.task.D), float(cfg.task.time_limit)
    out = []
    for i in range(eps.count):
        x, v, F_h, W = eps.trace(i, "x"), eps.trace(i, "v"), eps.trace(i, "F_h"), eps.info["W"][i]
        m = episode_metrics(x, v, F_h, D=D, W=float(W), dt=dt, hold_ticks=hold_ticks,
                            jerk_cutoff=cutoff, time_limit=limit)  # fmt: skip
        shape = gain_shape(
            eps.trace(i, "G_H"), v, x, D=D, W=float(W), G_min=float(cfg.plant.G_min),
            G_nom=float(cfg.plant.G_nom), G_max=float(cfg.plant.G_max),
        )  # fmt: skip
        m["gain_shape"] = float(shape["all"])
        m.update(trial_costs(per_trial, m["effort"], m["jerk"]))
        # the reward's view: mean over the episode's decision chunks of scaled effort and jerk
        P, J = chunk_measures(v, F_h, dt, cutoff, chunk)
        m.update(chunk_costs(per_chunk, P, J))
        for key in SHIELD:
            if key in eps.info:
                m[key] = float(eps.info[key][i])
        m["subject"] = int(eps.info["subject"][i])
        m["id"] = int(round(float(eps.info["fitts_id"][i])))
        out.append(m)
    return out


def scoring_config(cfg: DictConfig) -> DictConfig:
    """``cfg`` with the w its costs are reported at: ``eval.w`` ("reward": the reward's own)."""
    if cfg.eval.w == "reward":
        return cfg
    return derive(cfg, reward=OmegaConf.merge(cfg.reward, {"w": float(cfg.eval.w)}))


def trial_costs(scoring: Reward, P: float, J: float) -> dict[str, float]:
    """The thesis' trial-level cost: w P_s + (1 - w) J_s of the whole trial's P and J."""
    Ps, Js = (float(v) for v in scoring.scaled(np.float64(P), np.float64(J)))
    return {"effort_scaled": Ps, "jerk_scaled": Js, "cost_trial": scoring.combine(Ps, Js)}


def chunk_costs(scoring: Reward, P: np.ndarray, J: np.ndarray) -> dict[str, float]:
    """The mean over chunks of the scaled chunk effort and jerk, and their cost."""
    Ps, Js = scoring.scaled(P, J)
    Ps, Js = float(np.mean(Ps)), float(np.mean(Js))
    return {"effort_scaled_chunk": Ps, "jerk_scaled_chunk": Js,
            "cost_chunk": scoring.combine(Ps, Js)}  # fmt: skip


def summary_row(
    controller: str, human: str, fitts_id: int, episodes: list[dict[str, float]], confidence: float
) -> dict[str, float | str | int]:
    row: dict[str, float | str | int] = {"controller": controller, "human": human, "id": fitts_id}
    row.update(summarize(episodes, confidence, metrics=(*METRICS, *SCALED, "gain_shape", *SHIELD)))
    return row


def human_name(cfg: DictConfig) -> str:
    return str(cfg.human.kind)


def evaluate_config(
    cfg: DictConfig, progress: bool = True
) -> tuple[list[dict], list[dict], Episodes]:
    """Evaluate the configured controller: (rows, per-episode metrics, episodes)."""
    eps = run_episodes(
        cfg,
        int(cfg.eval.episodes),
        seed=int(cfg.seed),
        progress=progress,
        desc=controller_name(cfg),
    )
    per_episode = measure(scoring_config(cfg), eps)
    for e in per_episode:
        e["controller"] = controller_name(cfg)
        e["human"] = human_name(cfg)
    row = summary_row(
        controller_name(cfg), human_name(cfg), int(cfg.id), per_episode, float(cfg.eval.confidence)
    )
    return [row], per_episode, eps


def write_outputs(
    run_dir: Path,
    rows: list[dict],
    per_episode: list[dict] | None = None,
    eps: Episodes | None = None,
) -> None:
    run_dir = Path(run_dir)
    write_json(run_dir / "metrics.json", {"rows": rows})
    atomic_write(run_dir / "metrics.csv", lambda p: p.write_text(csv_text(rows)))
    if per_episode:
        cols = ["controller", "human", "id", "subject", *METRICS, *SCALED, "gain_shape",
                *SHIELD, "peak_force", "peak_speed"]  # fmt: skip
        atomic_write(run_dir / "episodes.csv", lambda p: p.write_text(csv_text(per_episode, cols)))
    if eps is not None:
        arrays = {f"trace_{k}": eps.traces[k].astype(np.float32) for k in TRACE_KEYS}
        arrays.update({f"info_{k}": v for k, v in eps.info.items()})
        atomic_write(run_dir / "traces.npz", lambda p: np.savez_compressed(p.open("wb"), **arrays))


def format_table(rows: list[dict], metrics: Iterable[str] = (*METRICS, "cost_trial", "cost_chunk"),
                 tag: str = "ci95") -> str:  # fmt: skip
    """Plain text table of means with the half-widths of their intervals."""
    names = ["success_rate" if m == "success" else m for m in metrics]
    header = ["controller", "human", "id", "n", *names]
    lines = [header]
    for r in rows:
        cells = [str(r["controller"]), str(r["human"]), str(r["id"]), str(r["episodes"])]
        for m in names:
            cells.append(_cell(r.get(m), r.get(f"{m}_{tag}")))
        lines.append(cells)
    widths = [max(len(line[i]) for line in lines) for i in range(len(header))]
    return "\n".join(
        "  ".join(c.ljust(w) for c, w in zip(line, widths, strict=True)) for line in lines
    )


def _cell(mean, half) -> str:
    if mean is None or np.isnan(mean):
        return "nan"
    if half is None or np.isnan(half):
        return f"{mean:.3g}"
    return f"{mean:.3g} ± {half:.2g}"
