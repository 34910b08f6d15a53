"""Resolve every ``auto`` artifact of a config once, at the top of a command.

    cfg = prepare(cfg)      # each ``auto`` becomes the path of a cached, content-addressed file

The walk follows the artifact graph: trial store -> reward scalers (the Pareto analysis) ->
intent estimator -> learned person -> agent. Whatever is missing is built into the cache and
announced (one line each). Two processes that need the same missing artifact build it once: the
first holds a lock beside it, the other waits and then reuses it. Everything below this module
(the env, the people, the estimator, the policies) only accepts resolved paths.
"""

from __future__ import annotations

import fcntl
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import partial
from pathlib import Path

from omegaconf import DictConfig, OmegaConf, open_dict

from comanip.agents.policies import resolve_precision
from comanip.artifacts.checkpoints import check_given, identity
from comanip.artifacts.keys import USE, digest, section_key
from comanip.artifacts.scalers import make_reward
from comanip.artifacts.store import DataError, TrialStore
from comanip.config import validate
from comanip.humans import cvae
from comanip.intent import estimator
from comanip.stages import pareto
from comanip.stages.collect import build_store, store_path
from comanip.utils import check_writable, write_json

ARTIFACTS = ("store", "scalers", "intent", "human", "agent")


def prepare(cfg: DictConfig, *, skip: tuple[str, ...] = (), store: bool = False,
            say=print) -> DictConfig:  # fmt: skip
    """A copy of ``cfg`` whose ``auto`` artifacts (those it uses, but not those in ``skip``:
    what the calling command makes itself) are explicit paths. The trial store is resolved
    when an artifact is fitted on it, or with ``store=True`` (a command that reads it). The
    config is validated first, so a bad value fails before anything is built."""
    validate(cfg)
    _check_given_paths(cfg, skip)
    out = cfg.copy()
    found: list[TrialStore] = []

    def the_store() -> TrialStore:
        if not found:
            found.append(resolve_store(out, say=say))
            if out.data.store == "auto":
                out.data.store = str(found[0].path)
        return found[0]

    with open_dict(out):
        if out.agent.kind == "ddqn":  # this machine's arithmetic, explicit before any key
            out.agent.precision = resolve_precision(out.agent)
        if store:
            the_store()
        if _wants(out.reward.scalers, "scalers", skip):
            out.reward.scalers = str(_cached(out, the_store(), pareto.cache_path, _fit_scalers,
                                             "Pareto analysis", say))  # fmt: skip
        fits_person = cvae.learned(out) and _wants(out.human.checkpoint, "human", skip)
        if fits_person:  # first: recorded people need no estimator for simulated trials
            _recorded_people_only(out, the_store())
        if _uses_estimator(out) and _wants(out.intent.checkpoint, "intent", skip):
            out.intent.checkpoint = str(_cached(out, the_store(), estimator.cache_path,
                                                _fit_intent, "intent estimator", say))  # fmt: skip
        if fits_person:
            out.human.checkpoint = str(_cached(out, the_store(), cvae.cache_path,
                                               partial(_fit_human, say=say), "C-VAE person",
                                               say))  # fmt: skip
        if out.agent.kind == "ddqn" and _wants(out.agent.checkpoint, "agent", skip):
            out.agent.checkpoint = str(resolve_agent_checkpoint(out, say=say))
    return out


def _recorded_people_only(cfg: DictConfig, store: TrialStore) -> None:
    """A recorded store has no panel to simulate (from rest outside the zone, under adaptive
    gains): its person is keyed and fitted on its own trials alone, without recovery or
    adaptive-gain trials, so its closed loop replays the recorded gains (the resolved config
    says so)."""
    if store.synthetic:
        return
    cfg.human.recovery_trials = 0
    cfg.human.adaptive_trials = 0
    cfg.human.rollout_gain = "replay"


def _uses_estimator(cfg: DictConfig) -> bool:
    """The estimator runs in the env, or its gains made part of the learned person's data
    (``human.adaptive_trials``, the identity search's adaptive cells; the same fit settings
    whether ``intent`` is on or not)."""
    learns_adaptive = cvae.learned(cfg) and cvae.under_estimator_gains(cfg.human)
    return cfg.intent.kind == "ann" or learns_adaptive


def _check_given_paths(cfg: DictConfig, skip: tuple[str, ...]) -> None:
    uses = {"intent.checkpoint": _uses_estimator(cfg) and "intent" not in skip,
            "human.checkpoint": cvae.learned(cfg) and "human" not in skip,
            "agent.checkpoint": cfg.agent.kind == "ddqn" and "agent" not in skip}  # fmt: skip
    for key, used in uses.items():
        value = str(OmegaConf.select(cfg, key))
        if used and value not in ("auto", "none", ""):
            check_given(value, key)


def _wants(value, name: str, skip: tuple[str, ...]) -> bool:
    return str(value) == "auto" and name not in skip


# --------------------------------------------------------------------------- the store
def resolve_store(cfg: DictConfig, progress: bool = True, say=print) -> TrialStore:
    """The store at ``data.store``; with ``auto``, build the synthetic one if it is missing."""
    path = store_path(cfg)
    if cfg.data.store == "auto" and not path.exists():
        check_writable(path.parent)
        with artifact_lock(path, say):
            if not path.exists():
                say(f"comanip: no trial store for this config yet; collecting it into {path}")
                build_store(cfg, progress=progress)
    return TrialStore.load(path)


# --------------------------------------------------------------------------- fitted artifacts
def _cached(cfg: DictConfig, store: TrialStore, cache_path: Callable, fit: Callable, what: str,
            say) -> Path:  # fmt: skip
    """The cached artifact for this data and these settings, fitted first if it is missing."""
    path = cache_path(cfg, store.data_hash)
    if not path.exists():
        check_writable(path.parent)
        with artifact_lock(path, say):
            if not path.exists():  # another process may have made it while we waited
                say(f"comanip: no {what} for this data yet; fitting it into {path}")
                fit(cfg, store, path)
    return path


def _fit_scalers(cfg, store, path) -> None:
    write_json(path, pareto.analyze(cfg, store))


def _fit_intent(cfg, store, path) -> None:
    from comanip.stages.fit_intent import fit_and_report

    fit_and_report(cfg, store, out_dir=None, cache_to=path)


def _fit_human(cfg, store, path, say=print) -> None:
    from comanip.stages.fit_human import fit_model, keep_restart, restart_config

    restarts = int(cfg.human.restarts)
    if restarts == 0:
        fit_model(cfg, store, cache_to=path)
        return
    # each restart is the plain fit at its own seed, cached as one: nothing is fitted twice
    fits = []
    for k in range(restarts + 1):
        again = restart_config(cfg, k)
        seed = int(again.human.fit_seed)
        fits.append((seed, _cached(again, store, cvae.cache_path, _fit_human,
                                   f"C-VAE person (restart {k}, fit seed {seed})", say)))
    by_floors = cfg.human.restart_choice == "floors"
    if by_floors:
        say(f"comanip: judging the {restarts + 1} restarts on the training panel's fidelity "
            "floors")  # fmt: skip
    kept = keep_restart(cfg, store, fits, path)
    rows = kept["restarts"]
    gaps = ", ".join(f"{r['spread_gap']:.2f}" for r in rows)
    why = f"the least spread gap of {gaps}"
    if by_floors:
        why = (f"of those missing the fewest training-panel floors "
               f"({', '.join(str(len(r['floors_missed'])) for r in rows)}), {why}")
    say(f"comanip: kept restart {kept['kept_restart']} of the C-VAE person ({why})")


# --------------------------------------------------------------------------- the agent
def training_key(cfg: DictConfig) -> str:
    """What a trained agent depends on: the key fields of every section that shapes its
    training (:mod:`comanip.artifacts.keys`), the seed and the task, the reward's actual
    scalers and weight, and the exact person and estimator it was trained with (their tensors
    and settings, not where their files lie). ``cfg`` must be prepared (its person, estimator
    and scalers explicit)."""
    # train: how best.pt is selected
    sections = ("agent", "plant", "task", "schedule", "env", "safety", "faults", "human",
                "train")  # fmt: skip
    parts = {k: section_key(cfg, k, USE) for k in sections}
    parts["id"], parts["seed"] = int(cfg.id), int(cfg.seed)
    reward = make_reward(cfg)  # the content of the scalers, wherever they were read from
    parts["reward"] = section_key(cfg, "reward", USE) | {
        "w": reward.w,
        "scalers": reward.scalers.to_dict() if reward.scalers else None,
    }
    if cvae.learned(cfg):  # the fitted model itself
        parts["human_checkpoint"] = identity(cfg.human.checkpoint, "human.checkpoint",
                                                  "human")  # fmt: skip
    if cfg.human.kind != "cvae":  # the synthetic people (alone or in the population)
        parts["panel"] = section_key(cfg, "panel", USE)
    if cfg.train.validation == "panel":  # best.pt is picked on people of this panel
        parts["validation_panel"] = section_key(cfg, "panel", USE)
    if cfg.intent.kind != "none":
        parts["intent"] = identity(cfg.intent.checkpoint, "intent.checkpoint", "intent")
    return digest(parts)


def agent_run_dir(cfg: DictConfig) -> Path:
    """Where the cache keeps the training run of this (prepared) setup's agent."""
    return Path(cfg.paths.cache) / "agents" / f"ddqn-{training_key(cfg)}"


def agent_is_cached(cfg: DictConfig, say=print) -> bool:
    """Has this setup's agent been trained into the cache (its final.pt written)?"""
    ready = prepare(cfg, skip=("agent",), say=say)
    return (agent_run_dir(ready) / "checkpoints" / "final.pt").exists()


def resolve_agent_checkpoint(cfg: DictConfig, say=print) -> Path:
    """``agent.checkpoint``: a path, or ``auto``: the cache, training the agent first (with
    ``python -m comanip.train``'s loop, saying so) when this exact setup has none yet."""
    if cfg.agent.checkpoint != "auto":
        return Path(cfg.agent.checkpoint)
    cfg = prepare(cfg, skip=("agent",), say=say)
    run_dir = agent_run_dir(cfg)
    final = run_dir / "checkpoints" / "final.pt"
    if not final.exists():
        check_writable(run_dir.parent)
        with artifact_lock(final, say):
            if not final.exists():
                from comanip.stages.train import run

                say(f"comanip: no trained DDQN agent for this setup yet (seed {cfg.seed}, id "
                    f"{cfg.id}); training it into {run_dir}")  # fmt: skip
                run(cfg, run_dir)
    return final.with_name(f"{cfg.agent.select}.pt")  # training writes both


# --------------------------------------------------------------------------- locking
@contextmanager
def artifact_lock(path: Path, say=print) -> Iterator[None]:
    """An exclusive lock beside ``path`` for as long as it is being built (``flock``: released
    by the OS if the holder dies)."""
    lock = Path(path).parent / f".{Path(path).name}.lock"
    lock.parent.mkdir(parents=True, exist_ok=True)
    with lock.open("a") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            say(f"comanip: another process is building {path}; waiting for it")
            fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def describe(cfg: DictConfig) -> dict[str, str]:
    """The artifact paths a prepared config uses (for run records)."""
    view = OmegaConf.to_container(cfg, resolve=True)
    return {"store": view["data"]["store"], "scalers": view["reward"]["scalers"],
            "intent": view["intent"]["checkpoint"], "human": view["human"].get("checkpoint"),
            "agent": view["agent"].get("checkpoint")}  # fmt: skip


__all__ = ["ARTIFACTS", "DataError", "agent_is_cached", "agent_run_dir", "artifact_lock",
           "prepare", "resolve_agent_checkpoint", "resolve_store", "training_key"]
