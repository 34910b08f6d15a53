"""Fit the C-VAE person and report its fidelity: ``python -m comanip.fit_human``.

Trains on the fixed-gain trials of the store (default: the synthetic store in the cache), and
for a synthetic store on recovery and adaptive-gain trials of its panel too, with a
trial-level train/validation split, early stopping on the validation loss, then fine-tunes in
closed loop, and writes into
the run dir ``human.pt`` (also cached, where ``human.checkpoint=auto`` finds it),
``human_metrics.json`` (validation reconstruction error and KL), and the fidelity report:
closed-loop simulations with the learned person under the three fixed gains at ID 4 and 6
side by side with the stored trials (``fidelity.json``, ``fig_fidelity_profiles.png``,
``fig_fidelity_metrics.png``), their diversity across seeds, the spread between its people
(``fig_subjects.png``) and where in the reach they part (``fig_subject_phases.png``), the
same against a panel of other people (``panel.seed + fidelity.heldout_offset``) the model
never saw, and the person under adaptive gains (:mod:`comanip.stages.fidelity`).
"""

from __future__ import annotations

import contextlib
import json
import logging
import shutil
import tempfile
import warnings
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from comanip.agents.policies import (
    AnnAgentConfig,
    FixedAgentConfig,
    RandomPolicy,
    make_policy,
    reset_inputs,
)
from comanip.artifacts.checkpoints import (
    CheckpointError,
    describe_kernels,
    load_checkpoint,
    save_checkpoint,
)
from comanip.artifacts.store import TrialStore
from comanip.config import CONDITIONS as FIXED
from comanip.config import FITTS_IDS, ConfigError, derive, schema_of, validate
from comanip.episodes.analysis import normalized_profile, trial_metrics
from comanip.episodes.rollout import measure, run_episodes
from comanip.humans.cvae import (
    CHANNELS,
    CVAEHumanConfig,
    build,
    cvae_part,
    fit_settings,
    gain_rate,
    kl_divergence,
    load_cvae,
    perceive,
    push,
    step,
    whom,
)
from comanip.intent.estimator import NoIntentConfig, make_intent, switched_on
from comanip.progress import Progress
from comanip.reporting.human import (
    fig_fidelity_metrics,
    fig_fidelity_profiles,
    fig_subject_phases,
    fig_subject_spread,
)
from comanip.sim.plant import make_plant
from comanip.sim.safety import make_shield
from comanip.sim.schedule import make_schedule
from comanip.sim.task import zone_width
from comanip.stages.collect import panel_config
from comanip.stages.fidelity import (
    FLOORS,
    RECOVERY_LIMIT,
    recovery,
    under_adaptive_gains,
)
from comanip.stages.fidelity import report as adaptive_report
from comanip.stages.identity import calibrate, spread_targets
from comanip.utils import EarlyStopping, seed_everything, write_json

log = logging.getLogger(__name__)
COMPARED = ("F_ave", "movement_time", "effort")  # within 20 % of the data
ALSO = ("v_ave", "jerk", "success")
# subject identity: per cell, the sd over people of their means within 30 % of the panel's;
# one person's trial-to-trial sd within a factor 3 of a subject's (the diversity floor)
BETWEEN_BAND, WITHIN_FACTOR = 0.30, 3.0
FIXED_SUCCESS_MIN = 0.9  # the share of a fixed-gain cell's episodes the learned person parks in
# where in the reach the people's movement time and effort part (comanip.sim.metrics): shown
# beside the floor, not a floor (docs/results.md, session 38)
REACH_PHASES = ("transport_time", "approach_time", "approach_effort")
PANEL_DRAWS = 2000  # panels drawn from the learned person's people for ``panel_range``


# --------------------------------------------------------------------------- data
def channels(a: dict, D: float) -> torch.Tensor:
    """A trial's per-tick arrays -> the model's CHANNELS ``[T, 4]``."""
    x = np.stack([a["F_h"], a["v"], a["G_H"], D - a["x"]], 1)
    return torch.from_numpy(x.astype(np.float32))


def trial_channels(store: TrialStore, i: int) -> torch.Tensor:
    return channels(store.trial(i), float(store.manifest["D"]))


def batch_tensors(seqs: list[torch.Tensor], window: int):
    """Padded windows [B, T, window, 4], d2t [B, T], next-tick force [B, T], mask [B, T].

    Before a trial the cart is at rest: force and velocity 0, the trial's first gain and d2t.
    """
    T = max(len(s) for s in seqs) - 1
    B = len(seqs)
    padded = torch.zeros(B, T + window, len(CHANNELS))
    target = torch.zeros(B, T)
    mask = torch.zeros(B, T, dtype=torch.bool)
    for b, s in enumerate(seqs):
        n = len(s) - 1
        padded[b, : window - 1, 2:] = s[0, 2:]
        padded[b, window - 1 : window - 1 + n + 1] = s
        target[b, :n] = s[1:, 0]
        mask[b, :n] = True
    windows = padded.unfold(1, window, 1)[:, :T].transpose(2, 3)  # [B, T, window, 4]
    return windows, windows[:, :, -1, 3], target, mask


ADAPTIVE_CONTROLLERS = ("ann", "random")  # who drives the gains of the adaptive-gain trials


def adaptive_gain_trials(cfg: DictConfig, store: TrialStore,
                         progress: bool = True) -> list[dict]:  # fmt: skip
    """``human.adaptive_trials`` trials per subject and ID of the store's panel under each of
    ``ADAPTIVE_CONTROLLERS`` (ANN-only; ANN with a uniformly random multiplier each decision),
    recorded as the store records its trials: the person's response to the gain changes layer
    two makes, which the fixed-gain protocol never shows it (a deviation from the thesis)."""
    _require_synthetic(store, "adaptive_trials", "under adaptive gains")
    k = int(cfg.human.adaptive_trials)
    subjects = sorted({int(t["subject"]) for t in store.trials})
    cells = [(s, fid) for s in subjects for fid in FITTS_IDS for _ in range(k)]
    # the store's own setup (the panel's people, the eager tick) under the estimator's gains
    base = derive(panel_config(cfg), agent=AnnAgentConfig(), intent=switched_on(cfg.intent))
    reset = {"subject": torch.tensor([s for s, _ in cells]),
             "fitts_id": torch.tensor([float(f) for _, f in cells])}  # fmt: skip
    D, out = float(cfg.task.D), []
    for n, controller in enumerate(ADAPTIVE_CONTROLLERS):
        seed = int(cfg.source.seed) + 1 + n  # not the store's own episodes
        policy = Recorded(RandomPolicy(len(base.env.multipliers), seed) if controller == "random"
                          else make_policy(base))  # fmt: skip
        eps = run_episodes(base, len(cells), seed=seed, batch=len(cells), policy=policy,
                           reset=reset, progress=progress, desc=f"adaptive trials ({controller})")
        per_tick = policy.multipliers(base.env.multipliers, int(base.env.decision_ticks))
        for i, (subject, fid) in enumerate(cells):
            a = {key: eps.trace(i, key) for key in ("F_h", "v", "G_H", "x")}
            ticks = len(a["x"])
            out.append({"subject": subject, "id": fid, "controller": controller,
                        "channels": channels(a, D), "multiplier": per_tick[i, :ticks]})  # fmt: skip
    return out


class Recorded:
    """A policy that also keeps the action it picked at each decision (of a single batch)."""

    def __init__(self, policy):
        self.policy, self.actions = policy, []

    def __call__(self, td):
        td = self.policy(td)
        self.actions.append(td["action"].reshape(-1).clone())
        return td

    def reset_inputs(self, n: int) -> dict[str, torch.Tensor]:
        return reset_inputs(self.policy, n)

    def multipliers(self, table, decision_ticks: int) -> torch.Tensor:
        """``[episodes, ticks]``: the multiplier in force at each tick."""
        picked = torch.tensor(list(table))[torch.stack(self.actions, 1)]
        return picked.repeat_interleave(decision_ticks, 1)


def _require_synthetic(store: TrialStore, option: str, how: str) -> None:
    if not store.synthetic:
        raise ConfigError(f"human.{option}", (
            f"simulates the store's synthetic panel {how}; the store {store.path} holds "
            f"recorded trials (source {store.manifest.get('source')}): set "
            f"human.{option}=0"))  # fmt: skip


# where a recovery trial starts, in half zone widths from the target (either side, uniform)
RECOVERY_OFFSETS = (1.0, 5.0)


def recovery_trials(cfg: DictConfig, store: TrialStore, progress: bool = True) -> list[dict]:
    """``human.recovery_trials`` trials per subject and ID of the store's panel from a cart at
    rest outside the zone, short of it or past it (``RECOVERY_OFFSETS``), under the fixed
    gains in turn: how a person corrects from rest, which the protocol's reaches from x = 0
    seldom show (the panel's people overshoot while moving and pull back; the learned person,
    once at rest past the zone, may never have seen that state). A deviation from the
    thesis, on by default (``human.recovery_trials=0`` turns it off)."""
    _require_synthetic(store, "recovery_trials", "from starts outside the zone")
    k = int(cfg.human.recovery_trials)
    subjects = sorted({int(t["subject"]) for t in store.trials})
    cells = [(s, fid, FIXED[r % len(FIXED)]) for s in subjects for fid in FITTS_IDS
             for r in range(k)]  # fmt: skip
    gen = torch.Generator().manual_seed(int(cfg.source.seed) + 11)  # not the store's draws
    lo, hi = RECOVERY_OFFSETS
    halves = lo + (hi - lo) * torch.rand(len(cells), generator=gen)
    side = torch.where(torch.rand(len(cells), generator=gen) < 0.5, -1.0, 1.0)
    D = float(cfg.task.D)
    half = torch.tensor([zone_width(D, fid) / 2 for _, fid, _ in cells])
    reset = {"subject": torch.tensor([s for s, _, _ in cells]),
             "fitts_id": torch.tensor([float(f) for _, f, _ in cells]),
             "G_fixed": torch.tensor([float(cfg.plant[f"G_{c}"]) for _, _, c in cells]),
             "x0": (D + side * halves * half).float()}  # fmt: skip
    eps = run_episodes(panel_config(cfg), len(cells), seed=int(cfg.source.seed) + 11,
                       batch=len(cells), reset=reset, progress=progress,
                       desc="recovery trials")  # fmt: skip
    out = []
    for i, (subject, fid, _) in enumerate(cells):
        a = {key: eps.trace(i, key) for key in ("F_h", "v", "G_H", "x")}
        out.append({"subject": subject, "id": fid, "channels": channels(a, D)})
    return out


def split(idx: list[int], fraction: float, seed: int) -> tuple[list[int], list[int]]:
    perm = torch.randperm(len(idx), generator=torch.Generator().manual_seed(seed))
    order = [idx[i] for i in perm]
    cut = int(round(fraction * len(order)))
    return sorted(order[:cut]), sorted(order[cut:])


# --------------------------------------------------------------------------- training
def losses(model, seqs, ids, window, force_noise=0.0, gen=None, slow_weight=1.0, subjects=None,
           rate: float = 1.0):  # fmt: skip
    """(reconstruction MSE, KL) over a batch of trials; ``gen`` given: training (z sampled,
    noise on the encoder's force channel against exposure bias); ``subjects``: the trials'
    subject indices (with subject identity); ``rate``: the perceived gain's (``gain_rate``)."""
    windows, d2t, target, mask = batch_tensors(seqs, window)
    fitts_id = torch.tensor(ids, dtype=torch.float32)[:, None]
    noise = None
    if gen is not None:
        noise = torch.randn(*windows.shape[:2], model.decoder.latent, generator=gen)
        if force_noise > 0:
            jitter = torch.randn(windows.shape[:-1], generator=gen) * force_noise * model.std[0]
            windows = windows.clone()
            windows[..., 0] += jitter
    y, mu, logvar = model(windows, d2t, fitts_id, noise, _person(model, subjects), rate)
    t = (target - model.mean[0]) / model.std[0]
    m = mask.float()
    if slow_weight != 1.0:  # parking: small corrective forces the MSE would otherwise ignore
        slow = windows[:, :, -1, 1].abs() < 0.03
        m = m * torch.where(slow, slow_weight, 1.0)
    recon = ((y - t) ** 2 * m).sum() / m.sum()
    kl = (kl_divergence(mu, logvar) * m).sum() / m.sum()
    return recon, kl


def _person(model, subjects: list[int] | None) -> torch.Tensor | None:
    return None if subjects is None else model.person(torch.tensor(subjects))


def fit_model(
    cfg: DictConfig, store: TrialStore, cache_to: Path | None = None, progress: bool = True
) -> tuple[object, dict]:
    """Train on the fixed-gain trials; returns (model, metrics), writes the checkpoint.

    Teacher forcing first (the encoder reads the recorded window, the decoder predicts the next
    force), then closed-loop fine-tuning (the person drives the plant), then with
    ``human.identity_steps`` the subjects' search and its ``identity_rounds``;
    docs/models.md. With ``human.adaptive_trials`` the panel's trials under adaptive gains
    join both, split by trial as the fixed-gain ones are."""
    h = cfg.human
    fixed = [i for i, t in enumerate(store.trials) if t["condition"] in FIXED]
    if len(fixed) < 4:
        raise ValueError("human: the store needs fixed-gain trials (min/nom/max) to fit the C-VAE")
    train_idx, val_idx = split(fixed, float(h.train_fraction), int(h.fit_seed))
    seqs = {i: trial_channels(store, i) for i in fixed}
    ids = {i: float(store.trials[i]["id"]) for i in fixed}
    whose = {i: store.trials[i]["subject"] for i in fixed}
    added = {}  # simulated trials beside the store's (indices after its own), by kind
    multipliers = {}  # an adaptive trial's per-tick multipliers, for the gain loop
    for kind, make in (("adaptive_trials", adaptive_gain_trials),
                       ("recovery_trials", recovery_trials)):  # fmt: skip
        if int(h[kind]) > 0:
            start = len(store.trials) + sum(len(v) for v in added.values())
            added[kind] = []
            for k, t in enumerate(make(cfg, store, progress), start):
                seqs[k], ids[k], whose[k] = t["channels"], float(t["id"]), t["subject"]
                if "multiplier" in t:
                    multipliers[k] = t["multiplier"]
                added[kind].append(k)
            more_train, more_val = split(added[kind], float(h.train_fraction), int(h.fit_seed))
            train_idx, val_idx = train_idx + more_train, val_idx + more_val
    torch.manual_seed(int(h.fit_seed))
    index = {s: k for k, s in enumerate(sorted(set(whose.values())))}
    model = build(fit_settings(cfg), len(index))
    if model.condition_on_zone:
        model.task_D.fill_(float(store.manifest["D"]))
    subj = None  # each trial's subject index, with subject identity
    if model.subjects is not None:
        subj = {i: index[whose[i]] for i in seqs}
    stacked = torch.cat([seqs[i] for i in train_idx])
    model.mean.copy_(stacked.mean(0))
    model.std.copy_(stacked.std(0).clamp_min(1e-6))
    rate = gain_rate(float(h.gain_tau), float(cfg.plant.dt))  # the perceived gain's
    history = teacher_forcing(h, model, seqs, ids, train_idx, val_idx, progress, subj, rate)
    rollout_history = []
    if int(h.rollout_epochs) > 0:
        rollout_history = finetune_closed_loop(cfg, model, store, train_idx, seqs, ids, progress,
                                               subj, rate, multipliers)  # fmt: skip
    identity_history = []
    if int(h.identity_steps) > 0:
        scratch = Path(cache_to).parent if cache_to is not None else None
        identity_history = calibrate_identity(cfg, model, store, train_idx, index, scratch,
                                              progress)  # fmt: skip
        for r in range(int(h.identity_rounds)):  # the decoder trained where the people now are
            again = round_config(cfg, r)
            with frozen_identity(model):
                rollout_history += tagged(finetune_closed_loop(
                    again, model, store, train_idx, seqs, ids, progress, subj, rate,
                    multipliers), round=r + 1)  # fmt: skip
            identity_history += tagged(calibrate_identity(
                again, model, store, train_idx, index, scratch, progress), round=r + 1)
            if float(h.identity_round_spread_weight) > 0:  # then pulled harder apart
                identity_history += tagged(calibrate_identity(
                    pulled_apart(again, cfg, r), model, store, train_idx, index, scratch,
                    progress), round=r + 1, spread_weight=float(h.identity_round_spread_weight))
    model.eval()
    with torch.no_grad():
        v_recon, v_kl = losses(model, [seqs[i] for i in val_idx], [ids[i] for i in val_idx],
                               int(h.window), subjects=_pick(subj, val_idx), rate=rate)  # fmt: skip
    metrics = {
        "val_recon_mse_normalized": float(v_recon),
        "val_recon_rmse_N": float(torch.sqrt(v_recon) * model.std[0]),
        "val_kl": float(v_kl),
        "epochs_run": len(history),
        "train_trials": len(train_idx),
        "validation_trials": len(val_idx),
        # of those, simulated under adaptive gains / from starts outside the zone
        "adaptive_trials": len(added.get("adaptive_trials", [])),
        "recovery_trials": len(added.get("recovery_trials", [])),
        "data_hash": store.data_hash,
        "history": history,
        "rollout_history": rollout_history,
        "identity_history": identity_history,
    }
    manifest = fit_manifest(cfg, model, store, metrics)
    if model.subjects is not None:  # whose vector is which (store subject ids, by index)
        manifest["subjects"] = sorted(index)
    if cache_to is not None:  # its metrics beside it, whoever asked for the fit
        write_json(Path(cache_to).with_suffix(".json"), metrics)
        save_checkpoint(cache_to, "human", model.state_dict(), manifest)
    metrics["manifest"] = manifest
    return model, metrics


ROUND_SEED = 300  # a round's fit-seed offset (``round_config``): noise apart from the fit's
APART_SEED = 500  # the same, for its search at ``identity_round_spread_weight``


def round_config(cfg: DictConfig, r: int) -> DictConfig:
    """``cfg`` for round ``r`` (from 0) of ``human.identity_rounds``: its closed-loop epochs
    and roughness weight, its continued search's steps and episodes, on noise of its own."""
    human = cfg.human.copy()
    h = cfg.human
    human.rollout_epochs = int(h.identity_round_epochs)
    if h.identity_round_roughness_weight is not None:
        human.rollout_roughness_weight = float(h.identity_round_roughness_weight)
    human.identity_steps = int(h.identity_round_steps)
    human.identity_episodes = int(h.identity_round_episodes)
    human.fit_seed = int(h.fit_seed) + ROUND_SEED + r
    return derive(cfg, human=human)


def pulled_apart(again: DictConfig, cfg: DictConfig, r: int) -> DictConfig:
    """Round ``r``'s config ``again`` for its second search: at the round's spread weight,
    on noise of its own."""
    human = again.human.copy()
    human.identity_spread_weight = float(cfg.human.identity_round_spread_weight)
    human.fit_seed = int(cfg.human.fit_seed) + APART_SEED + r
    return derive(again, human=human)


RESTART_TAIL = 5  # the last search's last steps a restart is judged on: each step's draws


def restart_config(cfg: DictConfig, k: int) -> DictConfig:
    """Restart ``k`` (0: the fit itself) of ``human.restarts``: the whole fit at fit seed
    ``fit_seed + k * restart_stride``, without restarts of its own, so its cache key is the
    plain fit's at that seed (either one reuses the other)."""
    human = cfg.human.copy()
    human.fit_seed = int(cfg.human.fit_seed) + k * int(cfg.human.restart_stride)
    human.restarts = 0
    human.restart_stride = CVAEHumanConfig.restart_stride
    human.restart_choice = CVAEHumanConfig.restart_choice
    return derive(cfg, human=human)


def restart_gap(metrics: dict) -> float:
    """A fit's spread gap (``spread_gap``: the training subjects' sd per cell against the
    panel's, squared log ratios summed) at its last search's means, over that search's last
    ``RESTART_TAIL`` steps: each step measures it on draws of its own."""
    history = metrics["identity_history"]
    phase = (history[-1].get("round", 0), history[-1].get("spread_weight"))
    last = [h["spread"] for h in history if (h.get("round", 0), h.get("spread_weight")) == phase]
    return float(np.mean(last[-RESTART_TAIL:]))


def training_floors(cfg: DictConfig, checkpoint: Path, store: TrialStore,
                    progress: bool = True) -> list[str]:  # fmt: skip
    """The fidelity floors ``checkpoint``'s person misses on the training panel (``store``'s
    people), each named: the report's training-panel part, on its episodes and seed: the fixed
    gains (F_ave, movement time, effort within 20 %; parks in ``FIXED_SUCCESS_MIN``; the
    orderings), the adaptive gains, recovery. The held-out panel is not simulated: it judges."""
    human = cfg.human.copy()
    human.checkpoint = str(checkpoint)
    cfg = derive(cfg, human=human)
    missed = fixed_gain_misses(cfg, checkpoint, store, progress)
    panel = {"training": int(cfg.panel.seed)}
    for r in under_adaptive_gains(cfg, panel, int(cfg.fidelity.adaptive_episodes), progress):
        where = f"ID {r['id']} {r['controller']}"
        missed += [f"{where} {k} {r[k]['rel_error']:+.0%}" for k in FLOORS if not r[k]["within"]]
        if not r["success"]["within"]:
            missed.append(f"{where} success {100 * r['success']['gap_points']:+.0f} points")
    missed += [f"recovery ID {r['id']} {r['start']} {r['parked']:.0%}"
               for r in recovery(cfg, int(cfg.fidelity.recovery_episodes)) if not r["within"]]
    return missed


def fixed_gain_misses(cfg: DictConfig, checkpoint: Path, store: TrialStore,
                      progress: bool = True) -> list[str]:  # fmt: skip
    """``training_floors``' fixed-gain part: each cell as ``fidelity_report`` simulates it."""
    data = data_cells(cfg, store)
    sims = {cell: simulate(cfg, checkpoint, *cell, int(cfg.fidelity.episodes), int(cfg.seed))[1]
            for cell in Progress(sorted(data), desc="fixed-gain floors",
                                 disable=None if progress else True, leave=False)}  # fmt: skip
    fixed = compare(sims, data)
    missed = []
    for c in fixed["cells"]:
        cell = f"G_{c['condition']} ID {c['id']}"
        missed += [f"{cell} {k} {c[f'{k}_rel_error']:+.0%}" for k in COMPARED
                   if not c[f"{k}_within_20pct"]]  # fmt: skip
        if c["success_sim"] < FIXED_SUCCESS_MIN:
            missed.append(f"{cell} success {c['success_sim']:.2f}")
    return missed + [name for name, o in fixed["orderings"].items() if o["sim"] != o["data"]]


def keep_restart(cfg: DictConfig, store: TrialStore, fits: list[tuple[int, Path]], to: Path,
                 progress: bool = True) -> dict:  # fmt: skip
    """Of the restarts' cached fits (``fits``: (fit seed, checkpoint), restart k at index k),
    the one ``human.restart_choice`` keeps written to ``to``, its metrics beside it with every
    restart's gap, seed (and floors missed): the least ``restart_gap``, of those that miss the
    fewest ``training_floors`` with ``floors``. A choice on the training panel alone: the
    held-out one still judges it."""
    rows, found = [], []
    for k, (seed, path) in enumerate(fits):
        metrics = cached_metrics(path)
        if not metrics.get("identity_history"):  # a fit cached before its metrics were kept
            raise CheckpointError(f"human checkpoint {path}: no search history beside it to "
                                  "judge the restart by; delete it to refit")  # fmt: skip
        found.append(metrics)
        rows.append({"restart": k, "fit_seed": seed, "spread_gap": restart_gap(metrics),
                     "val_recon_rmse_N": metrics["val_recon_rmse_N"]})  # fmt: skip
    by_floors = cfg.human.restart_choice == "floors"
    if by_floors:  # every restart simulated before anything is written
        for row, (_, path) in zip(rows, fits, strict=True):
            row["floors_missed"] = training_floors(restart_config(cfg, row["restart"]), path,
                                                   store, progress)  # fmt: skip
    kept = min(rows, key=lambda r: (len(r["floors_missed"]) if by_floors else 0,
                                    r["spread_gap"]))["restart"]  # fmt: skip
    state, manifest = load_checkpoint(fits[kept][1], "human")
    metrics = {**found[kept], "restarts": rows, "kept_restart": kept}
    write_json(to.with_suffix(".json"), metrics)
    save_checkpoint(to, "human", state, {**manifest, "restarts": rows, "kept_restart": kept})
    return metrics


def tagged(rows: list[dict], **tags) -> list[dict]:
    """History ``rows`` with ``tags`` added to each (their round, its spread weight)."""
    return [{**row, **tags} for row in rows]


@contextlib.contextmanager
def frozen_identity(model):
    """The subjects' vectors and latent offsets held where they are (the decoder trains)."""
    tables = [t for t in (model.subjects, model.latents) if t is not None]
    for t in tables:
        t.weight.requires_grad_(False)
    try:
        yield
    finally:
        for t in tables:
            t.weight.requires_grad_(True)


def _pick(subj: dict | None, idx: list[int]) -> list[int] | None:
    return None if subj is None else [subj[i] for i in idx]


def teacher_forcing(h: DictConfig, model, seqs: dict, ids: dict, train_idx: list[int],
                    val_idx: list[int], progress: bool,
                    subj: dict | None = None, rate: float = 1.0) -> list[dict]:  # fmt: skip
    """Epochs of teacher-forced ELBO steps with early stopping on the validation trials; the
    best epoch's weights are restored. Returns the per-epoch validation history."""
    opt = torch.optim.Adam(model.parameters(), lr=float(h.lr))
    gen = torch.Generator().manual_seed(int(h.fit_seed))
    window, klw = int(h.window), float(h.kl_weight)
    stopper, history = EarlyStopping(int(h.patience)), []
    bar = Progress(range(int(h.epochs)), desc="fit human", disable=None if progress else True,
               leave=False)  # fmt: skip
    # batches of trials of similar length (little padding), in a new random order each epoch
    by_length = sorted(train_idx, key=lambda i: len(seqs[i]))
    batches = [by_length[k : k + int(h.batch)] for k in range(0, len(by_length), int(h.batch))]
    for epoch in bar:
        model.train()
        for b in torch.randperm(len(batches), generator=gen).tolist():
            recon, kl = losses(model, [seqs[i] for i in batches[b]], [ids[i] for i in batches[b]],
                               window, float(h.force_input_noise), gen, float(h.slow_weight),
                               _pick(subj, batches[b]), rate)  # fmt: skip
            opt.zero_grad()
            (recon + klw * kl).backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
        model.eval()
        with torch.no_grad():
            v_recon, v_kl = losses(model, [seqs[i] for i in val_idx], [ids[i] for i in val_idx],
                                   window, subjects=_pick(subj, val_idx), rate=rate)  # fmt: skip
        history.append({"epoch": epoch, "val_recon": float(v_recon), "val_kl": float(v_kl)})
        bar.set_postfix(recon=f"{float(v_recon):.4f}", kl=f"{float(v_kl):.3f}")
        if stopper.step(float(v_recon + klw * v_kl), model):
            break
    bar.close()
    stopper.restore(model)
    return history


def fit_manifest(cfg: DictConfig, model, store: TrialStore, metrics: dict) -> dict:
    """What the checkpoint records: the fit settings, the data and the input normalizer."""
    return {
        "config": fit_settings(cfg), "data_hash": store.data_hash, "store": str(store.path),
        "normalizer": {"channels": list(CHANNELS), "mean": model.mean.tolist(),
                       "std": model.std.tolist()},
        "val_recon_rmse_N": metrics["val_recon_rmse_N"],
    }  # fmt: skip


def cached_metrics(path: Path) -> dict:
    """The metrics a cached fit wrote beside its checkpoint; for a checkpoint without them
    (a cache from before they were written on every fit), what its manifest keeps."""
    side = path.with_suffix(".json")
    if side.exists():
        return json.loads(side.read_text())
    _, manifest = load_checkpoint(path, "human")
    log.warning("no metrics beside %s: only the manifest's validation RMSE is known", path)
    return {"val_recon_rmse_N": manifest["val_recon_rmse_N"], "val_kl": float("nan"),
            "epochs_run": 0, "data_hash": manifest["data_hash"]}  # fmt: skip


# --------------------------------------------------------------------------- closed loop
class GainLoop:
    """The adaptive trials' gains made again in the closed loop from the simulated cart, as
    the env's tick makes them: the estimator reads the simulated (v, F_h), the schedule
    integrates the trial's recorded multipliers, the shield bounds the result
    (``human.rollout_gain=estimator``). Detached: the person learns to answer the gains its
    own motion produces, not to steer them. A trial without multipliers (NaN: a fixed-gain
    one) keeps its recorded gain."""

    def __init__(self, estimator, schedule, shield):
        self.estimator, self.schedule, self.shield = estimator, schedule, shield

    @classmethod
    def of(cls, cfg: DictConfig) -> GainLoop:
        """The estimator (``intent.checkpoint``, resolved), schedule and shield of ``cfg``."""
        estimator = make_intent(derive(cfg, intent=switched_on(cfg.intent)))
        return cls(estimator, make_schedule(cfg), make_shield(cfg))

    def start(self, multiplier: torch.Tensor, G_rec: torch.Tensor) -> None:
        """A batch of trials at rest: ``multiplier`` and ``G_rec`` ``[B, T]``."""
        B = multiplier.shape[0]
        self.multiplier, self.G_rec = multiplier, G_rec
        self.adaptive = ~multiplier[:, 0].isnan()
        self.sim = {"intent_window": torch.zeros(B, self.estimator.window, 2),
                    "I": torch.zeros(B), "F_sensed": torch.zeros(B), "v_sensed": torch.zeros(B)}
        self.state = self.shield.initial_state(B)
        self.shield.reset(self.state, torch.ones(B, dtype=torch.bool), G_rec[:, 0])

    @torch.no_grad()
    def gain(self, t: int) -> torch.Tensor:
        """Tick ``t``'s gain, from what the loop observed up to the last tick."""
        sim, a = self.sim, self.multiplier[:, t]
        sim["multiplier"] = torch.nan_to_num(a, nan=1.0)
        sim["G_fixed"] = torch.where(self.adaptive, torch.nan, self.G_rec[:, t])
        self.estimator(sim)
        self.schedule(sim)
        G, _ = self.shield(self.state, sim["G_H"], sim["F_sensed"], sim["v_sensed"])
        return torch.where(self.adaptive, G, self.G_rec[:, t])

    def observe(self, v: torch.Tensor, F: torch.Tensor) -> None:
        """The tick's cart speed and force, as the sensors pass them on (no faults)."""
        v, F = v.detach(), F.detach()
        self.sim["v_sensed"], self.sim["F_sensed"] = v, F
        self.sim["intent_window"] = push(self.sim["intent_window"], torch.stack((v, F), -1))


def rollout_loss(model, plant, seqs, ids, window, extend: int, force_weight: float,
                 velocity_weight: float, subjects: list[int] | None, D: float,
                 rate: float = 1.0, multipliers: list | None = None,
                 loop: GainLoop | None = None, roughness_weight: float = 0.0,
                 subject_weight: float = 0.0, subject_by: str = "subject",
                 effort_weight: float = 0.0):  # fmt: skip
    """Free-running loss: the person drives the (differentiable) plant from rest (where each
    trial started: the task's ``D`` less its first d2t) under each
    trial's recorded gain (constant in a fixed-gain trial, replayed tick by tick in an
    adaptive-gain one; with ``loop``, an adaptive trial's gain is made again from the
    simulated cart and its ``multipliers``, per tick, None for a fixed-gain trial); the
    simulated cart must follow the recorded one and stay where it parked; with
    ``roughness_weight``, its force must also change from tick to tick as much as the
    recorded one (:func:`roughness_gap`); with ``subject_weight``, each subject's trials must
    on average push as hard and get as far as its records (:func:`subject_gap`; ``subject_by``
    ``trial``: each trial against its own record); with ``effort_weight``, each trial's
    effort (the work sum |F v| dt) must be its record's (:func:`effort_gap`).

    Teacher forcing alone trains a person that never has to recover from its own errors
    (exposure bias): in closed loop it stops short of the zone and never corrects.
    """
    B = len(seqs)
    T = max(len(s) for s in seqs) + extend
    x_rec = torch.zeros(B, T)
    v_rec = torch.zeros(B, T)  # zero after the trial: parked
    F_rec = torch.zeros(B, T)
    mask_x = torch.zeros(B, T)
    mask_F = torch.zeros(B, T)
    G_rec = torch.zeros(B, T)  # the recorded gain, replayed (held at its last value after)
    d2t0 = torch.stack([s[0, 3] for s in seqs])
    for b, s in enumerate(seqs):
        n = len(s)
        x_rec[b, :n] = D - s[:, 3]
        x_rec[b, n:] = D - s[-1, 3]  # parked: it stays there
        G_rec[b, :n] = s[:, 2]
        G_rec[b, n:] = s[-1, 2]
        F_rec[b, :n] = s[:, 0]
        v_rec[b, :n] = s[:, 1]
        mask_x[b, : n + extend] = 1.0
        mask_F[b, :n] = 1.0
    if loop is not None:
        loop.start(held(multipliers or [None] * B, T), G_rec)
    fitts_id = torch.tensor(ids, dtype=torch.float32)
    x = D - d2t0
    state = plant.initial_state(B, x.clone())
    win = torch.zeros(B, window, len(CHANNELS))
    win[..., 2] = G_rec[:, :1]
    win[..., 3] = d2t0[:, None]
    hidden = model.decoder.lstm.hidden_size
    h = torch.zeros(1, B, hidden)
    c = torch.zeros(1, B, hidden)
    F = torch.zeros(B)
    v = torch.zeros(B)
    xs, vs, Fs = [], [], []
    person = _person(model, subjects)
    seen = G_rec[:, 0]  # the perceived gain (``rate``), at rest at the trial's first
    G_last = G_rec[:, 0]
    for t in range(T):
        d2t = D - x
        G = G_rec[:, t] if loop is None else loop.gain(t)
        # as in the env: the window's newest row holds the last tick's gain, the plant this one's
        latest = torch.stack((F, v, G_last, d2t), -1)
        seen = perceive(seen, latest[:, 2], rate)
        F, win, h, c = step(model, win, h, c, latest, d2t, fitts_id, None, None, person, seen)
        x, v, _ = plant.step(state, F, G)
        if loop is not None:
            loop.observe(v, F)
        G_last = G
        xs.append(x)
        vs.append(v)
        Fs.append(F)
    xs, vs, Fs = torch.stack(xs, 1), torch.stack(vs, 1), torch.stack(Fs, 1)
    ex = ((xs - x_rec) / 0.01) ** 2  # in centimetres
    ev = ((vs - v_rec) / 0.1) ** 2  # a slow creep is cheap in position, not in velocity
    eF = ((Fs - F_rec) / model.std[0]) ** 2
    loss = ((ex + velocity_weight * ev) * mask_x).sum() / mask_x.sum() + force_weight * (
        eF * mask_F
    ).sum() / mask_F.sum()
    if roughness_weight > 0:
        loss = loss + roughness_weight * roughness_gap(Fs, F_rec, mask_F)
    if subject_weight > 0 and subjects is not None:
        sim, rec = (Fs, xs), (F_rec, x_rec)
        who = torch.tensor(subjects) if subject_by == "subject" else torch.arange(B)
        loss = loss + subject_weight * subject_gap(sim, rec, (mask_F, mask_x), who,
                                                   model.std[0])
    if effort_weight > 0:
        loss = loss + effort_weight * effort_gap((Fs, vs), (F_rec, v_rec), mask_x)
    return loss


def effort_gap(sim: tuple[torch.Tensor, torch.Tensor], rec: tuple[torch.Tensor, torch.Tensor],
               mask: torch.Tensor) -> torch.Tensor:
    """Mean over trials of the squared gap between the simulated and the recorded effort (the
    thesis' work, sum |F v| dt over ``mask``'s ticks: ``comanip.sim.metrics.effort`` batched
    and differentiable), relative to the recorded trials' mean (so the tick dt cancels).
    ``sim``/``rec``: (force, velocity) ``[B, T]``. The per-tick losses leave the
    force-for-time trade free: a subject can reach the zone as fast as its record while
    pushing harder (docs/results.md, session 31)."""
    def work(F: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        return ((F * v).abs() * mask).sum(1)

    e_sim, e_rec = work(*sim), work(*rec)
    return (((e_sim - e_rec) / e_rec.mean().clamp_min(1e-6)) ** 2).mean()


def subject_gap(sim: tuple[torch.Tensor, torch.Tensor], rec: tuple[torch.Tensor, torch.Tensor],
                masks: tuple[torch.Tensor, torch.Tensor], who: torch.Tensor,
                F_scale: torch.Tensor) -> torch.Tensor:  # fmt: skip
    """Mean over the batch's subjects of the squared gap between the simulated and recorded
    mean, over the subject's trials, of each trial's mean |F| (per ``F_scale``) and of its
    mean cart position (per cm). ``sim``/``rec``: (force, position) ``[B, T]``; ``masks``:
    their ticks; ``who``: each trial's subject (or any grouping: ``arange(B)`` compares each
    trial with its own record). The per-tick losses leave the subjects closer
    together than the panel's (docs/results.md): this asks for each one's level directly."""
    def trial_mean(v: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
        return (v * m).sum(1) / m.sum(1).clamp_min(1.0)

    (F_sim, x_sim), (F_rec, x_rec), (mask_F, mask_x) = sim, rec, masks
    F_gap = (trial_mean(F_sim.abs(), mask_F) - trial_mean(F_rec.abs(), mask_F)) / F_scale
    x_gap = (trial_mean(x_sim, mask_x) - trial_mean(x_rec, mask_x)) / 0.01
    per = [F_gap[who == k].mean() ** 2 + x_gap[who == k].mean() ** 2 for k in who.unique()]
    return torch.stack(per).mean()


def roughness_gap(F_sim: torch.Tensor, F_rec: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean over trials of the squared gap between the simulated and the recorded force's
    tick-to-tick RMS change, relative to the recorded mean: a regression loss on the force
    alone trains a person smoother than the data (its jerk too low); this asks for the data's
    roughness without asking for its tick-by-tick noise."""
    both = mask[:, 1:] * mask[:, :-1]

    def rms_change(F: torch.Tensor) -> torch.Tensor:
        d = F[:, 1:] - F[:, :-1]
        return torch.sqrt((d**2 * both).sum(1) / both.sum(1).clamp_min(1.0) + 1e-8)

    r_sim, r_rec = rms_change(F_sim), rms_change(F_rec)
    return (((r_sim - r_rec) / r_rec.mean()) ** 2).mean()


def held(multipliers: list, T: int) -> torch.Tensor:
    """``[B, T]`` per-tick multipliers, each trial's last held after it ends; NaN for a trial
    without (None)."""
    out = torch.full((len(multipliers), T), torch.nan)
    for b, m in enumerate(multipliers):
        if m is not None:
            m = torch.as_tensor(m, dtype=torch.float32)
            out[b, : len(m)] = m
            out[b, len(m) :] = m[-1]
    return out


def rollout_batches(train_idx: list[int], seqs: dict, size: int, how: str,
                    gen: torch.Generator) -> list[list[int]]:  # fmt: skip
    """One epoch's batches of trial indices, in a random order: ``by_length``, trials of like
    length together (the same batches every epoch: little padding); ``shuffled``, drawn anew
    at random (a batch's trials of one subject are then a sample of its trials, not its
    slower or its faster ones)."""
    if how == "shuffled":
        order = [train_idx[i] for i in torch.randperm(len(train_idx), generator=gen).tolist()]
        return [order[k : k + size] for k in range(0, len(order), size)]
    by_length = sorted(train_idx, key=lambda i: len(seqs[i]))
    batches = [by_length[k : k + size] for k in range(0, len(by_length), size)]
    return [batches[b] for b in torch.randperm(len(batches), generator=gen).tolist()]


def finetune_closed_loop(cfg, model, store, train_idx, seqs, ids, progress=True,
                         subj: dict | None = None, rate: float = 1.0,
                         multipliers: dict | None = None) -> list[dict]:  # fmt: skip
    """A few epochs of free-running training after teacher forcing (``human.rollout_*``);
    ``rate``: the perceived gain's (``gain_rate``), as in teacher forcing; ``multipliers``:
    the adaptive trials' per-tick multipliers (by trial index), which the gain loop of
    ``human.rollout_gain=estimator`` integrates."""
    h = cfg.human
    plant = make_plant(cfg)
    multipliers = multipliers or {}
    loop = GainLoop.of(cfg) if str(h.rollout_gain) == "estimator" else None
    opt = torch.optim.Adam(model.parameters(), lr=float(h.rollout_lr))
    gen = torch.Generator().manual_seed(int(h.fit_seed) + 7)
    extend = int(round(float(h.rollout_hold) / float(cfg.plant.dt)))
    history = []
    quiet = None if progress else True
    epochs = Progress(range(int(h.rollout_epochs)), desc="closed loop", disable=quiet)
    for epoch in epochs:
        model.train()
        total = 0.0
        for idx in rollout_batches(train_idx, seqs, int(h.rollout_batch), str(h.rollout_batches),
                                   gen):  # fmt: skip
            loss = rollout_loss(model, plant, [seqs[i] for i in idx], [ids[i] for i in idx],
                                int(h.window), extend, float(h.rollout_force_weight),
                                float(h.rollout_velocity_weight), _pick(subj, idx),
                                float(store.manifest["D"]), rate,  # the trials' D
                                [multipliers.get(i) for i in idx], loop,
                                float(h.rollout_roughness_weight),
                                float(h.rollout_subject_weight),
                                str(h.rollout_subject_by),
                                effort_weight=float(h.rollout_effort_weight))  # fmt: skip
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
            total += float(loss.detach()) * len(idx)
        history.append({"epoch": epoch, "rollout_loss": total / len(train_idx)})
    model.eval()
    return history


# --------------------------------------------------------------------------- identity
Cell = tuple[str, int]  # (a fixed gain or an adaptive controller, ID)
# what the search compares: at a fixed gain the between-subject floor's measures, under the
# estimator's gains the adaptive floors' (comanip.stages.fidelity); NaN where a cell has none
IDENTITY_MEASURES = (*COMPARED, *(k for k in FLOORS if k not in COMPARED))
# the identity search's unit of a latent offset, in the latent's standard units: a tenth of the
# prior's sd already moves a subject's cell means by one to two sd of the panel's
# between-subject spread (docs/results.md, session 26)
LATENT_UNIT = 0.1
TIMES = ("movement_time", "completion_time")  # never reached: the whole time limit
TARGET_EPISODES = 20  # per subject and adaptive cell, the panel's people simulated


def identity_targets(cfg: DictConfig, store: TrialStore, train_idx: list[int],
                     index: dict) -> tuple[list[Cell], np.ndarray, np.ndarray]:  # fmt: skip
    """The cells the search compares (fixed gains by ID, then with ``human.identity_adaptive``
    ANN-only and random multipliers at each ID); each training subject's (``index``: store
    subject -> its vector's row) means there [S, cells, measures]: at a fixed gain over its
    training trials, under adaptive gains over the store's panel simulated (as the fit's
    adaptive trials are); and the between-subject sd of those means [cells, measures]."""
    train = set(train_idx)
    per = [t for t in trial_metrics(store, cfg)
           if t["trial"] in train and t["condition"] in FIXED]  # fmt: skip
    cells = sorted({(t["condition"], t["id"]) for t in per},
                   key=lambda c: (c[1], FIXED.index(c[0])))  # fmt: skip
    targets = np.full((len(index), len(cells), len(IDENTITY_MEASURES)), np.nan)
    used = fixed_measures(cfg.human)
    cols = [IDENTITY_MEASURES.index(m) for m in used]
    for subject, k in index.items():
        for j, (gain, fid) in enumerate(cells):
            rows = [t for t in per
                    if (t["subject"], t["condition"], t["id"]) == (subject, gain, fid)]
            targets[k, j, cols] = [_mean(rows, m) for m in used]
    if bool(cfg.human.identity_adaptive):
        _require_synthetic(store, "identity_adaptive", "under adaptive gains")
        adaptive = [(c, fid) for fid in FITTS_IDS for c in ADAPTIVE_CONTROLLERS]
        order = [subject for subject, _ in sorted(index.items(), key=lambda kv: kv[1])]
        means, _ = cell_means(panel_config(cfg), adaptive, order, TARGET_EPISODES,
                              int(cfg.source.seed) + 11, cfg.intent)  # fmt: skip
        cells, targets = cells + adaptive, np.concatenate([targets, means], 1)
    with warnings.catch_warnings():  # a measure a cell does not compare has no sd: NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        return cells, targets, np.nanstd(targets, axis=0, ddof=1)


def fixed_measures(human: DictConfig) -> tuple[str, ...]:
    """What the search compares at a fixed gain: ``COMPARED`` and, with
    ``human.identity_parking``, the completion time (parking)."""
    return (*COMPARED, "completion_time") if bool(human.identity_parking) else COMPARED


def calibrate_identity(cfg: DictConfig, model, store: TrialStore, train_idx: list[int],
                       index: dict, scratch: Path | None,
                       progress: bool = True) -> list[dict]:  # fmt: skip
    """``human.identity_steps`` (comanip.stages.identity): the training subjects' vectors
    searched anew, the decoder frozen, against each subject's means in the cells of
    ``identity_targets``, and written into ``model``. The candidates are simulated as the
    training subjects of a checkpoint in ``scratch`` (the cache's folder; removed after)."""
    h = cfg.human
    if len(index) < 2:
        raise ConfigError("human.identity_steps", "needs two or more training subjects: "
                          "their spread is the search's unit")  # fmt: skip
    cells, targets, scale = identity_targets(cfg, store, train_idx, index)
    with tempfile.TemporaryDirectory(prefix=".identity.", dir=scratch) as tmp:
        path = Path(tmp) / "candidates.pt"
        human = as_fitted(cfg).human
        human.checkpoint = str(path)
        candidates_cfg = derive(cfg, human=human)

        def evaluate(vectors: torch.Tensor, episodes: int, step: int):
            save_candidates(cfg, model, store, vectors, path)
            groups = None  # with common noise, a subject's candidates (a row of them) one group
            if bool(h.identity_common_noise):
                per = len(vectors) // len(index)
                groups = [k // per for k in range(len(vectors))]
            return cell_means(candidates_cfg, cells, list(range(len(vectors))), episodes,
                              int(h.fit_seed) + 1000 * (step + 1), cfg.intent, groups)  # fmt: skip

        start = model.identity()  # [S, subject_dim (+ latent offsets, zero)]
        if h.identity_target == "spread":  # around the model's own level, measured on the
            # start with 4x the episodes (a third of a step): its noise would shift every target
            level = evaluate(start, 4 * int(h.identity_episodes), -1)[0]
            targets = spread_targets(targets, level)
        found, history = calibrate(start, targets, scale,
                                   evaluate, int(h.identity_steps), int(h.identity_candidates),
                                   int(h.identity_episodes), int(h.fit_seed), progress,
                                   units=identity_units(model, start),
                                   spread_weight=float(h.identity_spread_weight))  # fmt: skip
    model.set_identity(found)
    return history


def identity_units(model, start: torch.Tensor) -> torch.Tensor:
    """The search's unit per coordinate of ``start``: the subjects' own spread of their
    vectors; for the latent offsets (all zero at the start) ``LATENT_UNIT``."""
    units = start.std(0)  # (the search needs two or more subjects)
    if model.latents is not None:
        units[model.subjects.embedding_dim :] = LATENT_UNIT
    return units


def save_candidates(cfg: DictConfig, model, store: TrialStore, vectors: torch.Tensor,
                    path: Path) -> None:  # fmt: skip
    """``model`` with ``vectors`` as its subjects (one a row, as ``CVAE.identity``), as a
    checkpoint at ``path``."""
    vectors, offsets = model.split(vectors.detach().clone())
    state = {**model.state_dict(), "subjects.weight": vectors}
    if offsets is not None:
        state["latents.weight"] = offsets
    manifest = fit_manifest(cfg, model, store, {"val_recon_rmse_N": float("nan")})
    manifest["subjects"] = list(range(len(vectors)))
    save_checkpoint(path, "human", state, manifest)


def cell_means(cfg: DictConfig, cells: list[Cell], people: list, episodes: int, seed: int,
               intent: DictConfig,
               groups: list[int] | None = None) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """``cfg``'s person simulated as each of ``people`` (the env's subjects) ``episodes``
    times per cell (``intent``: the estimator of the adaptive cells): the means of
    ``IDENTITY_MEASURES`` and the variances of those means, [people, cells, measures].
    ``groups`` (one per person): the people of a group take the same draws, episode by
    episode (common random numbers, in one batch); None: each its own."""
    means = np.full((len(people), len(cells), len(IDENTITY_MEASURES)), np.nan)
    variances = np.full_like(means, np.nan)
    reset = {"subject": torch.tensor([p for p in people for _ in range(episodes)])}
    if groups is not None:
        reset["noise_stream"] = torch.tensor([g * episodes + e for g in groups
                                              for e in range(episodes)])  # fmt: skip
    for j, (kind, fid) in enumerate(cells):
        values = _cell_values(cfg, kind, fid, reset, seed + j, intent)
        for i in range(len(people)):
            mine = values[i * episodes : (i + 1) * episodes]
            means[i, j] = mine.mean(0)
            variances[i, j] = mine.var(0, ddof=1) / len(mine)
    return means, variances


def _cell_values(cfg: DictConfig, kind: str, fitts_id: int, reset: dict, seed: int,
                 intent: DictConfig) -> np.ndarray:  # fmt: skip
    """Each episode's ``IDENTITY_MEASURES`` [episodes, measures] at a fixed gain (``kind``
    in FIXED) or under the estimator's gains (ANN-only, or a random multiplier a decision)."""
    if kind in FIXED:
        sim_cfg = derive(cfg, agent=FixedAgentConfig(gain=kind), id=int(fitts_id),
                         intent=NoIntentConfig(window=int(cfg.intent.window)))  # fmt: skip
        policy, used = None, fixed_measures(cfg.human)
    else:
        sim_cfg = derive(cfg, agent=AnnAgentConfig(), intent=switched_on(intent),
                         id=int(fitts_id))  # fmt: skip
        policy = (RandomPolicy(len(sim_cfg.env.multipliers), seed) if kind == "random"
                  else make_policy(sim_cfg))  # fmt: skip
        used = tuple(FLOORS)
    n = len(reset["subject"])
    batch = n if "noise_stream" in reset else None  # streams are shared within a batch
    eps = run_episodes(sim_cfg, n, seed=seed, batch=batch, policy=policy, reset=reset,
                       progress=False)  # fmt: skip
    values = np.array([[r[k] if k in used else np.nan for k in IDENTITY_MEASURES]
                       for r in measure(sim_cfg, eps)], dtype=float)  # fmt: skip
    for k in set(TIMES) & set(used):
        col = IDENTITY_MEASURES.index(k)
        values[:, col] = np.nan_to_num(values[:, col], nan=float(cfg.task.time_limit))
    return values


# --------------------------------------------------------------------------- fidelity
def simulate(cfg: DictConfig, checkpoint: Path, gain: str, fitts_id: int, episodes: int,
             seed: int):  # fmt: skip
    """Closed loop with the learned person (this ``cfg.human``, from ``checkpoint``) under a
    fixed gain at one ID, on the same plant and task as ``cfg``."""
    human = cfg.human.copy()
    human.checkpoint = str(checkpoint)
    sim_cfg = derive(
        cfg, agent=FixedAgentConfig(gain=gain), id=int(fitts_id), human=human,
        intent=NoIntentConfig(window=int(cfg.intent.window)),
    )  # fmt: skip
    eps = run_episodes(sim_cfg, episodes, seed=seed, progress=False)
    return eps, measure(sim_cfg, eps)


def data_cells(cfg: DictConfig, store: TrialStore) -> dict[tuple[str, int], list[dict]]:
    per = trial_metrics(store, cfg)
    cells: dict[tuple[str, int], list[dict]] = {}
    for t in per:
        if t["condition"] in FIXED:
            cells.setdefault((t["condition"], t["id"]), []).append(t)
    return cells


def _mean(rows: list[dict], key: str) -> float:
    vals = np.array([r[key] for r in rows], dtype=float)
    vals = vals[~np.isnan(vals)]
    return float(vals.mean()) if vals.size else float("nan")


def compare(sim: dict, data: dict) -> dict:
    """Side by side per (condition, id): means, relative errors, within-20 % and orderings."""
    rows = []
    for (gain, fid), d in sorted(data.items(), key=lambda kv: (kv[0][1], FIXED.index(kv[0][0]))):
        s = sim[(gain, fid)]
        row = {"condition": gain, "id": fid, "sim_episodes": len(s), "data_trials": len(d)}
        for k in (*COMPARED, *ALSO):
            row[f"{k}_sim"], row[f"{k}_data"] = _mean(s, k), _mean(d, k)
            if k in COMPARED:
                rel = (row[f"{k}_sim"] - row[f"{k}_data"]) / row[f"{k}_data"]
                row[f"{k}_rel_error"] = rel
                row[f"{k}_within_20pct"] = bool(abs(rel) <= 0.2)
        rows.append(row)
    orderings = {}
    for fid in sorted({r["id"] for r in rows}):
        by = {r["condition"]: r for r in rows if r["id"] == fid}
        for k, falls in (("effort", True), ("jerk", False)):
            orderings[f"{k}_{'falls' if falls else 'rises'}_id{fid}"] = {
                side: _monotone([by[g][f"{k}_{side}"] for g in FIXED if g in by], falls)
                for side in ("sim", "data")
            }
    return {"cells": rows, "orderings": orderings}


def _monotone(values: list[float], falling: bool) -> bool:
    pairs = list(zip(values, values[1:], strict=False))
    return bool(all(a > b for a, b in pairs) if falling else all(a < b for a, b in pairs))


def fidelity_report(cfg: DictConfig, checkpoint: Path, store: TrialStore, out_dir: Path,
                    episodes: int = 60, progress: bool = True,
                    trained_on: bool = False) -> dict:  # fmt: skip
    """The fixed-gain fidelity of the learned person against ``store``'s people;
    ``trained_on``: the store it was fitted on, where a person with identity is also its
    training subjects (``subjects_as_trained``: the same people on both sides, so the
    between-subject floor asks no more than the model should do; new people against a panel
    of six compare two samples, which differ by themselves: ``spread_reference``)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cells = data_cells(cfg, store)
    sims, profiles = {}, {}
    for gain, fid in Progress(sorted(cells), desc="fidelity", disable=None if progress else True,
                          leave=False):  # fmt: skip
        eps, per = simulate(cfg, checkpoint, gain, fid, episodes, int(cfg.seed))
        sims[(gain, fid)] = per
        D = float(cfg.task.D)
        W = zone_width(D, fid)
        profiles[(gain, fid)] = [
            normalized_profile({k: eps.trace(i, k) for k in ("x", "v", "F_h")}, D, W)
            for i in range(eps.count)
        ]
    result = compare(sims, cells)
    result["diversity"] = diversity(cfg, checkpoint, store, episodes)
    result["subjects"] = subject_spread(cfg, checkpoint, store, cells, progress)
    if trained_on and _people_count(cfg, checkpoint):
        result["subjects_as_trained"] = subject_spread(as_panel(cfg), checkpoint, store, cells,
                                                       progress, int(cfg.fidelity.spread_draws))
        result["subjects_floor_by_chance"] = floor_by_chance(cells, int(cfg.seed))
        if int(cfg.fidelity.spread_draws) > 1:
            result["subjects_floor_by_chance_mean"] = floor_by_chance(cells, int(cfg.seed), True)
    fig_subject_spread(result["subjects"], COMPARED, BETWEEN_BAND, out_dir / "fig_subjects.png")
    fig_subject_phases(result.get("subjects_as_trained", result["subjects"]), REACH_PHASES,
                       out_dir / "fig_subject_phases.png")  # fmt: skip
    fig_fidelity_profiles(profiles, data_profiles(store), FIXED,
                          out_dir / "fig_fidelity_profiles.png")  # fmt: skip
    fig_fidelity_metrics(result["cells"], (*COMPARED, "v_ave", "jerk", "success"),
                         out_dir / "fig_fidelity_metrics.png")  # fmt: skip
    return result


def diversity(cfg: DictConfig, checkpoint: Path, store: TrialStore, episodes: int) -> dict:
    """Spread of F_ave and movement time under identical conditions (nominal gain, ID 6, one
    person): across simulated episodes (each its own noise draw) and across one subject's
    trials, the mean over people of each one's sd. A learned person with identity is simulated
    as the training subjects (``subject=panel``), so that the spread between its people does
    not count as the spread of one."""
    identity = _people_count(cfg, checkpoint) > 0
    if identity:
        cfg = as_panel(cfg)
    _, per = simulate(cfg, checkpoint, "nom", 6, episodes, int(cfg.seed) + 1)
    data = data_cells(cfg, store).get(("nom", 6), [])

    def sd(rows, k):
        vals = np.array([r[k] for r in rows], dtype=float)
        vals = vals[~np.isnan(vals)]
        return float(vals.std(ddof=1)) if vals.size > 1 else float("nan")

    def within(rows, k):  # the mean over people of each one's sd
        return _spread(rows, k, sorted({r["subject"] for r in rows}))[1]

    out = {"condition": "nom", "id": 6}
    for k in ("F_ave", "movement_time"):
        out[f"{k}_sd_sim"] = within(per, k) if identity else sd(per, k)
        out[f"{k}_sd_data_within_subject"] = within(data, k)
    return out


def _groups(rows: list[dict], key: str, people: list[int]) -> list[np.ndarray]:
    """Each person's values of ``key`` (NaN dropped), people with at least two."""
    groups = [np.array([r[key] for r in rows if r["subject"] == p], dtype=float) for p in people]
    groups = [g[~np.isnan(g)] for g in groups]
    return [g for g in groups if g.size > 1]


def _spread(rows: list[dict], key: str, people: list[int]) -> tuple[float, float]:
    """(sd over people of their means, mean over people of their sd) of ``key``."""
    groups = _groups(rows, key, people)
    if len(groups) < 2:
        return float("nan"), float("nan")
    means = [g.mean() for g in groups]
    return float(np.std(means, ddof=1)), float(np.mean([g.std(ddof=1) for g in groups]))


def panel_range(rows: list[dict], key: str, people: list[int], size: int,
                seed: int) -> tuple[float, float]:  # fmt: skip
    """The central 95 % of the sd of ``size`` people's means, the people drawn without
    replacement from ``people``: the spread a panel of that many of these people would show.
    A panel of six is a noisy sample of its population's spread (the sd of six means has a
    relative sd of ~30 %), so this, not a fixed band, says whether the panel could be six of
    them. NaN with no more people than ``size``."""
    means = np.array([g.mean() for g in _groups(rows, key, people)])
    if means.size <= size:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    sds = [np.std(rng.choice(means, size, replace=False), ddof=1) for _ in range(PANEL_DRAWS)]
    lo, hi = np.quantile(sds, [0.025, 0.975])
    return float(lo), float(hi)


def redrawn_ratios(rows: list[dict], key: str, people: list[int], rng: np.random.Generator,
                   one_side: bool = False) -> np.ndarray | None:  # fmt: skip
    """``PANEL_DRAWS`` ratios of two sds of the people's means, each with every person's trials
    drawn again (bootstrap, independently); ``one_side``: the numerator is the mean of the
    first draws' sds (a model measured without noise of its own). None with < 2 people."""
    groups = _groups(rows, key, people)
    if len(groups) < 2:
        return None

    def sds() -> np.ndarray:
        means = [g[rng.integers(0, g.size, (PANEL_DRAWS, g.size))].mean(1) for g in groups]
        return np.std(np.stack(means, 1), axis=1, ddof=1)

    first = sds()
    return (first.mean() if one_side else first) / sds()


def redraw_range(rows: list[dict], key: str, people: list[int], seed: int,
                 one_side: bool = False) -> tuple[float, float]:  # fmt: skip
    """The central 95 % of :func:`redrawn_ratios`: how far a perfect model of these same
    people, given as many trials, would fall from them by chance. Most cells of the panel's
    give ~0.9-1.1; one with a few outlying trials (ID 6's correction) gives far more than
    30 %, so the 30 % floor there is no test of the model. NaN with < 2 people."""
    ratios = redrawn_ratios(rows, key, people, np.random.default_rng(seed), one_side)
    if ratios is None:
        return float("nan"), float("nan")
    lo, hi = np.quantile(ratios, [0.025, 0.975])
    return float(lo), float(hi)


def floor_by_chance(cells: dict[tuple[str, int], list[dict]], seed: int,
                    one_side: bool = False) -> dict:  # fmt: skip
    """How often a perfect model of the panel's subjects (their own trials drawn again) meets
    the between-subject floor: in every (cell, measure) pair at once, and on average;
    ``one_side``: the model's spread averaged over draws (``fidelity.spread_draws``)."""
    rng = np.random.default_rng(seed)
    inside = []
    for cell in sorted(cells, key=lambda c: (c[1], FIXED.index(c[0]))):
        subjects = sorted({t["subject"] for t in cells[cell]})
        for k in COMPARED:
            ratios = redrawn_ratios(cells[cell], k, subjects, rng, one_side)
            if ratios is not None:
                inside.append(np.abs(ratios - 1.0) <= BETWEEN_BAND)
    if not inside:
        return {"pairs": 0, "all_within": float("nan"), "mean_within": float("nan"),
                "draws": PANEL_DRAWS}  # fmt: skip
    inside = np.stack(inside, 1)
    return {"pairs": inside.shape[1], "all_within": float(inside.all(1).mean()),
            "mean_within": float(inside.sum(1).mean()), "draws": PANEL_DRAWS}  # fmt: skip


def draw_spreads(rows: list[dict], key: str, people: list[int], per_person: int) -> np.ndarray:
    """The sd of the people's means in each draw, a draw the next ``per_person`` episodes of
    every person (in the order simulated); empty with < 2 people or no whole draw."""
    groups = [np.array([r[key] for r in rows if r["subject"] == p], dtype=float) for p in people]
    draws = min(g.size for g in groups) // per_person if groups else 0
    if len(groups) < 2 or draws < 1:
        return np.array([])
    cut = draws * per_person
    with warnings.catch_warnings():  # a draw whose episodes of one person are all NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        means = np.stack([np.nanmean(g[:cut].reshape(draws, per_person), 1) for g in groups], 1)
    return np.std(means, axis=1, ddof=1)


def expected_spread(rows: list[dict], key: str, people: list[int], per_person: int) -> float:
    """The mean over draws of :func:`draw_spreads`: the spread the model gives at the panel's
    trial count, without the noise of one draw. NaN with < 2 people or no whole draw."""
    return _finite_mean(draw_spreads(rows, key, people, per_person))


def _finite_mean(values: np.ndarray) -> float:
    values = values[~np.isnan(values)]
    return float(values.mean()) if values.size else float("nan")


def _expected_row(row: dict, key: str, sim: list[dict], data: list[dict], b_data: float,
                  subjects: list[int], seed: int) -> None:  # fmt: skip
    """The spread fields of the model averaged over draws (``fidelity.spread_draws``), against
    the panel's sd ``b_data``."""
    sds = draw_spreads(sim, key, list(range(row["people_sim"])), row["episodes_per_person"])
    b_mean = _finite_mean(sds)  # expected_spread, from the draws kept beside it
    row[f"{key}_between_sd_sim_mean"] = b_mean
    row[f"{key}_between_sd_sim_draws"] = sds.tolist()
    row[f"{key}_between_mean_ok"] = _in_band(b_mean, b_data)
    lo, hi = redraw_range(data, key, subjects, seed, one_side=True)
    row[f"{key}_between_mean_redraw_range"] = [lo, hi]
    row[f"{key}_between_mean_as_redrawn"] = bool(lo <= b_mean / b_data <= hi)


def subject_spread(cfg: DictConfig, checkpoint: Path, store: TrialStore,
                   cells: dict[tuple[str, int], list[dict]], progress: bool = True,
                   draws: int = 1) -> list[dict]:  # fmt: skip
    """Between- and within-person spread per fixed-gain cell, the learned person's people
    against the panel's subjects, each simulated person given as many episodes as a subject
    has trials. One average person (no subject identity) is split into as many groups of
    episodes as the panel has subjects: its "between" spread is then noise alone. With
    ``draws`` > 1 the rows also give the model's spread averaged over that many such draws
    (``{measure}_between_sd_sim_mean``): one draw is as noisy as the panel's trials."""
    rows, learned = [], _people_count(cfg, checkpoint)
    order = sorted(cells, key=lambda cell: (cell[1], FIXED.index(cell[0])))
    for gain, fid in Progress(order, desc="people", disable=None if progress else True,
                              leave=False):  # fmt: skip
        data = cells[(gain, fid)]
        subjects = sorted({t["subject"] for t in data})
        per_subject = max(2, round(len(data) / len(subjects)))
        n_people = learned or len(subjects)
        _, per = simulate(cfg, checkpoint, gain, fid, n_people * per_subject, int(cfg.seed) + 2)
        more = []  # draws 2.. of as many episodes per person, for the model's spread unblurred
        if draws > 1:
            _, more = simulate(cfg, checkpoint, gain, fid, n_people * per_subject * (draws - 1),
                               int(cfg.seed) + 3)  # fmt: skip
        if not learned:  # the average person: groups of episodes
            per = [{**r, "subject": k % n_people} for k, r in enumerate(per)]
            more = [{**r, "subject": k % n_people} for k, r in enumerate(more)]
        row = {"condition": gain, "id": fid, "people_sim": n_people, "subjects_data": len(subjects),
               "episodes_per_person": per_subject, "draws": draws}  # fmt: skip
        for k in COMPARED:
            b_sim, w_sim = _spread(per, k, list(range(n_people)))
            b_data, w_data = _spread(data, k, subjects)
            if draws > 1:
                _expected_row(row, k, per + more, data, b_data, subjects, int(cfg.seed))
            row.update({f"{k}_between_sd_sim": b_sim, f"{k}_between_sd_data": b_data,
                        f"{k}_within_sd_sim": w_sim, f"{k}_within_sd_data": w_data})  # fmt: skip
            row[f"{k}_between_ok"] = _in_band(b_sim, b_data)
            lo, hi = panel_range(per, k, list(range(n_people)), len(subjects), int(cfg.seed))
            row[f"{k}_between_range_sim"] = [lo, hi]
            row[f"{k}_between_plausible"] = bool(lo <= b_data <= hi)
            lo, hi = redraw_range(data, k, subjects, int(cfg.seed))
            row[f"{k}_between_redraw_range"] = [lo, hi]
            row[f"{k}_between_as_redrawn"] = bool(lo <= b_sim / b_data <= hi)
            row[f"{k}_within_ok"] = bool(1 / WITHIN_FACTOR <= w_sim / w_data <= WITHIN_FACTOR)
        row.update(phase_spreads(per + more, data, n_people, subjects, per_subject))
        rows.append(row)
    return rows


def phase_spreads(sim: list[dict], data: list[dict], n_people: int, subjects: list[int],
                  per_person: int) -> dict:  # fmt: skip
    """The sd over people of their means of each of ``REACH_PHASES``, simulated (the mean over
    draws of ``per_person`` episodes each, as the floor's) and the panel's: whether the
    people differ in the transport or in the approach, whose effort differs little."""
    out = {}
    for k in REACH_PHASES:
        out[f"{k}_between_sd_sim_mean"] = expected_spread(sim, k, list(range(n_people)),
                                                          per_person)  # fmt: skip
        out[f"{k}_between_sd_data"] = _spread(data, k, subjects)[0]
    return out


def as_panel(cfg: DictConfig) -> DictConfig:
    """The learned person with identity simulated as its training subjects."""
    return OmegaConf.merge(cfg, {"human": {"subject": "panel"}})


def as_fitted(cfg: DictConfig) -> DictConfig:
    """``as_panel`` at the vectors as learned: what the fit's search simulates. The scale
    (``human.subject_scale``) is a use of the fitted person, not in its key, so the fit must
    not see it: a fit searched at another scale would be cached under the plain fit's key."""
    return OmegaConf.merge(as_panel(cfg), {"human": {"subject_scale": 1.0}})


def _people_count(cfg: DictConfig, checkpoint: Path) -> int:
    """How many distinct people the learned person is (0: one average person)."""
    who = whom(load_cvae(checkpoint, cfg)[0], cfg.human)
    return 0 if who is None else len(who)


def data_profiles(store: TrialStore) -> dict[tuple[str, int], list[dict]]:
    """Normalized profiles of the store's fixed-gain trials per (gain, id)."""
    D = float(store.manifest["D"])
    data: dict = {}
    for i, row in enumerate(store.trials):
        if row["condition"] in FIXED:
            p = normalized_profile(store.trial(i), D, zone_width(D, row["id"]))
            data.setdefault((row["condition"], row["id"]), []).append(p)
    return data


# --------------------------------------------------------------------------- the command
def reference_configs(cfg: DictConfig) -> list[DictConfig]:
    """``fidelity.reference_panels`` more panels of the synthetic people, each with its store
    to collect (``data.store=auto``): seeds ``panel.seed + 1000 + i``, clear of the held-out
    and validation offsets."""
    n = int(cfg.fidelity.reference_panels)
    if n and cfg.source.kind != "synthetic":
        raise ConfigError("fidelity.reference_panels", f"{n} compares panels of the synthetic "
                          f"people; source={cfg.source.kind} has one set of people")  # fmt: skip
    base = int(cfg.panel.seed) + 1000
    return [OmegaConf.merge(cfg, {"panel": {"seed": base + i}, "data": {"store": "auto"}})
            for i in range(n)]  # fmt: skip


def panel_spreads(cfg: DictConfig, store: TrialStore) -> dict[str, float]:
    """The sd over a panel's subjects of their means, per fixed-gain cell and measure."""
    out = {}
    for (gain, fid), data in data_cells(cfg, store).items():
        subjects = sorted({t["subject"] for t in data})
        for k in COMPARED:
            out[f"G_{gain} ID {fid} {k}"] = _spread(data, k, subjects)[0]
    return out


def reported_spreads(rows: list[dict]) -> dict[str, float]:
    """``panel_spreads`` of a panel whose ``subject_spread`` rows are already made."""
    return {f"G_{r['condition']} ID {r['id']} {k}": r[f"{k}_between_sd_data"]
            for r in rows for k in COMPARED}  # fmt: skip


def _in_band(spread: float, reference: float) -> bool:
    """The subject-spread floor: within BETWEEN_BAND of the reference's."""
    return bool(abs(spread / reference - 1.0) <= BETWEEN_BAND)


def within_band(a: dict[str, float], b: dict[str, float]) -> int:
    """How many (cell, measure) spreads of ``a`` are within BETWEEN_BAND of ``b``'s."""
    return sum(_in_band(a[k], b[k]) for k in b)


def spread_reference(spreads: dict[int, dict[str, float]], training: int, held: int) -> dict:
    """What the between-subject floor asks of panels of the synthetic people themselves: how
    many (cell, measure) spreads of one panel are within the band of another's, for the
    training panel against the held-out one and, over the reference panels, for every
    ordered pair of panels and for the training panel against their root mean square."""
    out = {"band": BETWEEN_BAND, "of": len(spreads[training]),
           "training_vs_heldout": within_band(spreads[training], spreads[held])}
    if len(spreads) > 2:
        pairs = [within_band(spreads[a], spreads[b]) for a in spreads for b in spreads if a != b]
        # the root mean square over panels of each spread: the population's, as far as known
        rms = {k: float(np.sqrt(np.mean([sp[k] ** 2 for sp in spreads.values()])))
               for k in spreads[training]}  # fmt: skip
        out.update({"panels": sorted(spreads), "pairwise_mean": float(np.mean(pairs)),
                    "pairwise_range": [int(min(pairs)), int(max(pairs))],
                    "training_vs_rms": within_band(spreads[training], rms)})  # fmt: skip
    return out


def run(cfg: DictConfig, run_dir: Path, held_cfg: DictConfig,
        reference: list[DictConfig] = ()) -> dict:  # fmt: skip
    """The report on the prepared config's person (``human.checkpoint`` a path) against its
    store and against the held-out people's (``held_cfg``, prepared too); ``reference``: more
    prepared panels, for how far apart panels' spreads are (``spread_reference``)."""
    validate(cfg)
    seed_everything(int(cfg.seed))
    run_dir = Path(run_dir)
    store = TrialStore.load(cfg.data.store)
    cached = Path(cfg.human.checkpoint)
    public = cached_metrics(cached)
    shutil.copyfile(cached, run_dir / "human.pt")
    write_json(run_dir / "human_metrics.json", public)
    print(
        f"C-VAE person: validation force RMSE {public['val_recon_rmse_N']:.2f} N, "
        f"KL {public['val_kl']:.3f} ({public['epochs_run']} epochs)"
    )
    for r in public.get("restarts", []):  # human.restarts: which fit this is, and why
        kept = " (kept)" if r["restart"] == public["kept_restart"] else ""
        floors = ""
        if "floors_missed" in r:  # human.restart_choice=floors
            floors = f", training-panel floors missed {len(r['floors_missed'])}" + (
                f" ({'; '.join(r['floors_missed'])})" if r["floors_missed"] else "")
        print(f"  restart {r['restart']}: fit seed {r['fit_seed']}, spread gap "
              f"{r['spread_gap']:.2f}, validation RMSE {r['val_recon_rmse_N']:.2f} N"
              f"{floors}{kept}")  # fmt: skip
    kernels = load_checkpoint(cached, "human")[1].get("kernels")  # None: fitted before it
    print(f"  fitted with: {describe_kernels(kernels)}")
    report = {"human_metrics": {k: v for k, v in public.items() if "history" not in k},
              "fitted_with": kernels}  # fmt: skip
    episodes = int(cfg.fidelity.episodes)
    report["fidelity"] = fidelity_report(cfg, cached, store, run_dir, episodes, trained_on=True)
    held = int(held_cfg.panel.seed)
    report["heldout_people"] = {"panel_seed": held, **fidelity_report(
        held_cfg, cached, TrialStore.load(held_cfg.data.store), run_dir / "heldout",
        episodes)}  # fmt: skip
    spreads = {int(cfg.panel.seed): reported_spreads(report["fidelity"]["subjects"]),
               held: reported_spreads(report["heldout_people"]["subjects"])}  # fmt: skip
    spreads.update({int(c.panel.seed): panel_spreads(c, TrialStore.load(c.data.store))
                    for c in reference})  # fmt: skip
    report["subjects_reference"] = spread_reference(spreads, int(cfg.panel.seed), held)
    report["adaptive_gains"] = adaptive_report(cfg, run_dir)
    write_json(run_dir / "fidelity.json", report)
    for name, part in (("training panel", report["fidelity"]),
                       (f"held-out panel {held}", report["heldout_people"])):  # fmt: skip
        print(f"fidelity against the {name}:")
        for r in part["cells"]:
            print(
                "  "
                + f"G_{r['condition']} ID {r['id']}: "
                + ", ".join(
                    f"{k} {r[f'{k}_sim']:.3g} vs {r[f'{k}_data']:.3g}"
                    for k in (*COMPARED, "success")
                )
            )
        print_subjects(part["subjects"])
    if "subjects_as_trained" in report["fidelity"]:
        print("  the training subjects simulated (human.subject=panel), against themselves:")
        print_subjects(report["fidelity"]["subjects_as_trained"], ranged=False)
        chance = report["fidelity"]["subjects_floor_by_chance"]
        print(f"  a perfect model of them (their trials drawn again) meets the 30 % floor in all "
              f"{chance['pairs']} pairs in {chance['all_within']:.0%} of draws, in "
              f"{chance['mean_within']:.1f} on average")  # fmt: skip
        if "subjects_floor_by_chance_mean" in report["fidelity"]:
            rows = report["fidelity"]["subjects_as_trained"]
            met = sum(r[f"{k}_between_mean_ok"] for r in rows for k in COMPARED)
            chance = report["fidelity"]["subjects_floor_by_chance_mean"]
            print(f"  the simulated sd as the mean over {rows[0]['draws']} draws: within 30 % in "
                  f"{met} of {chance['pairs']} pairs; a perfect model, so measured, meets the "
                  f"floor in all in {chance['all_within']:.0%} of draws, in "
                  f"{chance['mean_within']:.1f} on average")  # fmt: skip
        print_phases(report["fidelity"]["subjects_as_trained"])
    print_reference(report["subjects_reference"])
    print_adaptive(report["adaptive_gains"])
    return report


def print_reference(ref: dict) -> None:
    line = (f"panels of the synthetic people against each other: the training panel's "
            f"between-subject sd within {ref['band']:.0%} of the held-out panel's in "
            f"{ref['training_vs_heldout']} of {ref['of']} (cell, measure) pairs")  # fmt: skip
    if "pairwise_mean" in ref:
        lo, hi = ref["pairwise_range"]
        line += (f"; over {len(ref['panels'])} panels, one within {ref['band']:.0%} of another "
                 f"in {ref['pairwise_mean']:.1f} on average ({lo}-{hi})")  # fmt: skip
    print(line)


def print_subjects(rows: list[dict], ranged: bool = True) -> None:
    """The spread rows; ``ranged``: mark the panel's sd outside the simulated people's range
    (not for as many simulated people as the panel has: they have no range)."""
    print("  between-person sd of the means, simulated vs the panel's (* outside 30 %"
          + ("; ~ outside the 95 % range of six of the simulated people's" if ranged else "")
          + "; ! outside the range of the panel's trials drawn again; [the simulated sd as the"
          " mean over draws]); within-person sd ratio (* outside a factor 3):")  # fmt: skip
    for r in rows:
        cells = [f"{k} {r[f'{k}_between_sd_sim']:.3g} vs {r[f'{k}_between_sd_data']:.3g}"
                 f"{'' if r[f'{k}_between_ok'] else '*'}"
                 f"{'~' if ranged and not r[f'{k}_between_plausible'] else ''}"
                 f"{'' if r[f'{k}_between_as_redrawn'] else '!'} " + _mean_cell(r, k)
                 + f"(x{r[f'{k}_within_sd_sim'] / r[f'{k}_within_sd_data']:.2f}"
                 f"{'' if r[f'{k}_within_ok'] else '*'})" for k in COMPARED]  # fmt: skip
        who = f"G_{r['condition']} ID {r['id']} ({r['people_sim']} people)"
        print(f"    {who}: " + ", ".join(cells))


def print_phases(rows: list[dict]) -> None:
    print("  where they part: between-person sd of the means of the reach's phases, simulated vs "
          "the panel's (transport, then the last tenth of the reach; no floor):")  # fmt: skip
    for r in rows:
        cells = [f"{k} {r[f'{k}_between_sd_sim_mean']:.3g} vs {r[f'{k}_between_sd_data']:.3g}"
                 for k in REACH_PHASES]  # fmt: skip
        print(f"    G_{r['condition']} ID {r['id']}: " + ", ".join(cells))


def _mean_cell(row: dict, key: str) -> str:
    """``[mean of N: sd*!] `` when the row has the model's spread averaged over draws."""
    if f"{key}_between_sd_sim_mean" not in row:
        return ""
    return (f"[mean of {row['draws']}: {row[f'{key}_between_sd_sim_mean']:.3g}"
            f"{'' if row[f'{key}_between_mean_ok'] else '*'}"
            f"{'' if row[f'{key}_between_mean_as_redrawn'] else '!'}] ")


def print_adaptive(part: dict) -> None:
    print("under adaptive gains, learned person vs the panel's people (relative error; success "
          "in points; * outside its floor):")  # fmt: skip
    for r in part["cells"]:
        cells = [f"{k} {r[k]['rel_error']:+.0%}{'' if r[k]['within'] else '*'}" for k in FLOORS]
        s = r["success"]
        cells.append(f"success {100 * s['gap_points']:+.0f}{'' if s['within'] else '*'}")
        print(f"  {r['panel']} ID {r['id']} {r['controller']}: " + ", ".join(cells))
        ph = r["phases"]  # where they part: force by stretch of the trial, re-entries
        span = "/".join(f"{a:g}-{b:g}" for a, b in ph["seconds"])
        force = {w: "/".join(f"{f:.1f}" for f in ph[w]["F_h"]) for w in ("learned", "panel")}
        print(f"      F_h over {span} s: learned {force['learned']} N, panel "
              f"{force['panel']} N; zone re-entries {ph['learned']['overshoot']:.2f} vs "
              f"{ph['panel']['overshoot']:.2f}")  # fmt: skip
    for r in part["recovery"]:
        print(f"  recovery ID {r['id']} from {r['start']} of the zone: parks in "
              f"{r['parked']:.0%} within {RECOVERY_LIMIT:g} s")  # fmt: skip


def heldout_config(cfg: DictConfig) -> DictConfig:
    """The same setup with the held-out people (``panel.seed + fidelity.heldout_offset``)."""
    held = int(cfg.panel.seed) + int(cfg.fidelity.heldout_offset)
    return OmegaConf.merge(cfg, {"panel": {"seed": held}, "data": {"store": "auto"}})


def with_cvae(cfg: DictConfig) -> DictConfig:
    """``python -m comanip.fit_human`` without ``human=cvae``: the C-VAE's defaults; with it,
    the config as given (its ``human.*`` overrides kept)."""
    schema = schema_of(cfg.human, "human")
    if schema is CVAEHumanConfig:
        return cfg
    if issubclass(schema, CVAEHumanConfig):  # a person built on it: its learned member
        return derive(cfg, human=cvae_part(cfg.human))
    return derive(cfg, human=CVAEHumanConfig())
