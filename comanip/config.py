"""Typed configuration: one dataclass schema per config group, registered in Hydra's ConfigStore.

Every YAML option in ``conf/<group>/`` starts from its schema (``defaults:
[/schema/<group>/<name>@_here_]``), so a value of the wrong type fails at composition with
the full key named by OmegaConf. Value rules (ranges, cross-field orderings) are checked when
the composed config becomes an object (:func:`validate`), and every message names its key.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf

from comanip.errors import UserError

FITTS_IDS = (4, 6)
# the people a grid evaluates on (heldout: synthetic people of panel.seed +
# fidelity.heldout_offset, the test people; validation: of panel.seed +
# train.validation_offset, whom choices are made on) and those its agents may train with
EVAL_HUMANS = ("cvae", "population", "parametric", "heldout", "validation")
TRAIN_HUMANS = ("cvae", "population", "parametric")
CONTROLLERS = ("fixed_min", "fixed_nom", "fixed_max", "ann", "ddqn")  # the five compared
# field metadata read by comanip.artifacts.keys: what a field changes (default: the fitted artifact)
NOT_IN_KEY = {"key": "none"}  # no artifact: a location, a switch of the console
USE_ONLY = {"key": "use"}  # not the fitted model of its section, but what is built with it
# a field added after artifacts were cached, whose default is the old behaviour: in the key
# only when set to something else, so what was cached before it stays valid
KEY_UNLESS_DEFAULT = {"key": "fit", "unless_default": True}
USE_UNLESS_DEFAULT = {"key": "use", "unless_default": True}  # the same, for a USE_ONLY field
# a USE_ONLY field that matters only with the env's compiled tick (in the key only then)
USE_WITH_COMPILE = {"key": "use", "only_with": "compile"}


def key_unless(old: object) -> dict:
    """A field whose default changed after artifacts were cached at ``old``: in the key unless
    it is ``old``, so those artifacts keep their keys and the new default gets its own."""
    return {"key": "fit", "unless": old}


def use_unless(old: object) -> dict:
    """``key_unless`` for a USE_ONLY field: in the key of what is built with the section's
    model (e.g. an agent trained with the person) unless it is ``old``."""
    return {"key": "use", "unless": old}


class ConfigError(UserError):
    """A config value is out of range; the message starts with the full key."""

    def __init__(self, key: str, message: str):
        self.key = key
        super().__init__(f"{key}: {message}")


def require(ok: bool, key: str, message: str) -> None:
    if not ok:
        raise ConfigError(key, message)


def require_weight(obj: Any, name: str, word: str) -> None:
    """A weight field: a number in [0, 1] or the one word that stands for a derived value."""
    value = getattr(obj, name)
    if isinstance(value, str):
        require(value == word, name, f"a number in [0, 1] or '{word}', got '{value}'")
        return
    require(isinstance(value, int | float) and not isinstance(value, bool), name,
            f"a number in [0, 1] or '{word}', got {value!r}")  # fmt: skip
    require(0.0 <= float(value) <= 1.0, name, f"must be in [0, 1], got {value}")


def require_positive(obj: Any, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        require(value > 0, name, f"must be > 0, got {value}")


def require_range(obj: Any, name: str) -> None:
    lo, hi = getattr(obj, name)
    require(lo <= hi, name, f"range [lo, hi] needs lo <= hi, got [{lo}, {hi}]")


# --------------------------------------------------------------------------- plant
@dataclass
class PlantConfig:
    """Admittance K/(tau s + 1) scaled by G_H, robot velocity loop with delay, cart on a rail."""

    dt: float = 0.008  # 125 Hz control and sample rate
    K: float = 0.01  # admittance gain, m/(N s)
    tau: float = 0.4  # admittance time constant, s
    G_min: float = 0.33
    G_nom: float = 1.0
    G_max: float = 2.68
    wn: float = 25.0  # robot velocity loop natural frequency, rad/s (docs/models.md)
    zeta: float = 0.8
    delay: float = 0.016  # command-to-motion delay, s; rounded to whole ticks
    cart_mass: float = 26.0  # kg
    viscous_friction: float = 6.0  # rail, N s/m
    coulomb_friction: float = 1.5  # rail, N
    coulomb_eps: float = 0.005  # m/s, smooths sign(v) so F_r stays continuous at rest

    def validate(self) -> None:
        require_positive(self, "dt", "K", "tau", "G_min", "G_nom", "G_max", "wn", "zeta",
                         "cart_mass")
        require(self.delay >= 0, "delay", f"must be >= 0, got {self.delay}")
        require(self.viscous_friction >= 0, "viscous_friction", "must be >= 0")
        require(self.coulomb_friction >= 0, "coulomb_friction", "must be >= 0")
        require(
            self.G_min < self.G_nom < self.G_max,
            "G_min",
            f"needs G_min < G_nom < G_max, got {self.G_min}, {self.G_nom}, {self.G_max}",
        )


# --------------------------------------------------------------------------- task
@dataclass
class TaskConfig:
    """Fitts reach-and-park: distance D, zone width W = D / (2^ID - 1), hold to succeed."""

    D: float = 0.40  # m
    hold_time: float = 2.0  # s held in the zone for success
    time_limit: float = 15.0  # s, then the episode is truncated

    def validate(self) -> None:
        require_positive(self, "D", "hold_time", "time_limit")
        require(self.hold_time < self.time_limit, "hold_time", "must be shorter than time_limit")


# --------------------------------------------------------------------------- panel
@dataclass
class PanelConfig:
    """The synthetic subject panel: each subject draws its parameters uniformly from a range."""

    seed: int = 0
    n_subjects: int = 6
    fitts_a: list[float] = field(default_factory=lambda: [1.0, 1.4])  # s
    fitts_b: list[float] = field(default_factory=lambda: [0.22, 0.34])  # s / bit
    speed_gain_exp: list[float] = field(default_factory=lambda: [0.15, 0.28])  # T ~ G^-exp
    reaction_delay: list[float] = field(default_factory=lambda: [0.08, 0.14])  # s
    stiffness: list[float] = field(default_factory=lambda: [120.0, 250.0])  # N/m
    damping: list[float] = field(default_factory=lambda: [50.0, 80.0])  # N s/m
    compensation: list[float] = field(default_factory=lambda: [0.65, 0.9])  # impedance ~ G^-c
    ff_accuracy: list[float] = field(default_factory=lambda: [0.8, 0.95])  # internal model
    gain_bias: list[float] = field(default_factory=lambda: [0.9, 1.1])  # perceived / true G
    gain_perception_tau: list[float] = field(default_factory=lambda: [0.2, 0.5])  # s
    aim_error: list[float] = field(default_factory=lambda: [0.008, 0.014])  # sd, fraction of D
    correction_time: list[float] = field(default_factory=lambda: [0.5, 0.8])  # s
    noise_sd: list[float] = field(default_factory=lambda: [0.04, 0.07])  # signal-dependent
    noise_floor: list[float] = field(default_factory=lambda: [0.6, 1.0])  # N
    tremor_amp: list[float] = field(default_factory=lambda: [0.3, 0.6])  # N
    tremor_freq: list[float] = field(default_factory=lambda: [8.0, 11.0])  # Hz
    force_limit: list[float] = field(default_factory=lambda: [60.0, 85.0])  # N
    noise_cutoff: float = 6.0  # Hz, motor noise bandwidth

    def validate(self) -> None:
        require(self.n_subjects >= 1, "n_subjects", "must be >= 1")
        require_positive(self, "noise_cutoff")
        for name in self.ranges():
            require_range(self, name)

    @staticmethod
    def ranges() -> tuple[str, ...]:
        return (
            "fitts_a", "fitts_b", "speed_gain_exp", "reaction_delay", "stiffness", "damping",
            "compensation", "ff_accuracy", "gain_bias", "gain_perception_tau", "aim_error",
            "correction_time", "noise_sd", "noise_floor", "tremor_amp", "tremor_freq",
            "force_limit",
        )  # fmt: skip


@dataclass
class SplitConfig:
    """How fit_intent (and fit_human) hold data out: by trial (75/25) or one subject out."""

    kind: str = "trials"  # trials | subject
    train_fraction: float = 0.75
    holdout_subject: str = "0"  # split=subject: the label of the subject left out

    def validate(self) -> None:
        require(self.kind in ("trials", "subject"), "kind", "trials | subject")
        require(0 < self.train_fraction < 1, "train_fraction", "must be in (0, 1)")
        require(bool(self.holdout_subject), "holdout_subject", "a subject label")


# --------------------------------------------------------------------------- schedule
@dataclass
class ScheduleConfig:
    """G_H = G_min + (G_max - G_min) sigmoid(alpha I + beta), I = integral of c a K_HII dt."""

    c: float = 2.5  # reaches near G_max over a typical acceleration phase (~0.5 s)
    alpha: float = 3.0
    I_lim: float = 2.0

    def validate(self) -> None:
        require_positive(self, "alpha", "I_lim")


# --------------------------------------------------------------------------- env
@dataclass
class EnvConfig:
    decision_ticks: int = 40  # ticks per agent decision (one env step)
    obs_ticks: int = 10  # ticks of (v, F_h, G_H, K_HII) in the agent's observation
    multipliers: list[float] = field(default_factory=lambda: [5.0, 2.0, 1.0, 0.5, 0.2])
    # keep every tick (x, v, F_h, F_r, G_H, K_HII, d2t) for analysis
    record: bool = field(default=False, metadata=NOT_IN_KEY)
    jerk_cutoff: float = 10.0  # Hz, first-order low-pass on v before differencing for jerk
    # one torch.compile'd graph per tick (docs/performance.md): the people's draws are then
    # made by the env before each tick, so the same seed gives other (equally distributed)
    # episodes than the eager tick: in the keys of what is simulated (agents), not of fits
    compile: bool = field(default=False, metadata=USE_UNLESS_DEFAULT)
    # ticks per compiled graph: Inductor fuses across them (fewer, larger kernels) and Dynamo
    # checks its guards once per graph, at a compile time that grows with it (~8 s a tick)
    compile_ticks: int = field(default=8, metadata=USE_WITH_COMPILE)

    def validate(self) -> None:
        require(self.decision_ticks >= 1, "decision_ticks", "must be >= 1")
        require(
            1 <= self.obs_ticks <= self.decision_ticks,
            "obs_ticks",
            f"must be in [1, decision_ticks={self.decision_ticks}], got {self.obs_ticks}",
        )
        require(len(self.multipliers) >= 1, "multipliers", "needs at least one multiplier")
        require(1.0 in self.multipliers, "multipliers", "must contain 1.0 (the ANN-only action)")
        require_positive(self, "jerk_cutoff")
        require(self.compile_ticks >= 1, "compile_ticks", "must be >= 1")


@dataclass
class ParetoConfig:
    """The Pareto analysis that fits the reward scalers and chooses w."""

    w_step: float = 0.05  # grid of w in [0, 1]
    group_by: list[str] = field(default_factory=lambda: ["subject", "id"])  # one winner each
    n_quantiles: int = 101  # of the jerk quantile transform

    def validate(self) -> None:
        require(0 < self.w_step <= 0.5, "w_step", "must be in (0, 0.5]")
        for g in self.group_by:
            require(g in ("subject", "id", "condition", "session"), "group_by", f"unknown '{g}'")
        require(self.n_quantiles >= 2, "n_quantiles", "must be >= 2")


@dataclass
class FidelityConfig:
    """The C-VAE's fidelity report (fit_human)."""

    episodes: int = 60  # simulated episodes per (gain, id) cell
    heldout_offset: int = 100  # held-out people: panel.seed + this
    # under adaptive gains (comanip.stages.fidelity): episodes per (panel, id, controller)
    # and person, and per recovery start
    adaptive_episodes: int = 100
    recovery_episodes: int = 100
    # a trained agent to check the person under too: a checkpoint path ({id} is filled in),
    # or none
    agent: str = field(default="none", metadata=NOT_IN_KEY)
    # how far apart two panels of the synthetic people are in their between-subject spread:
    # this many more panels (panel.seed + 1000, + 1001, ...), each collected into the cache
    reference_panels: int = field(default=0, metadata=NOT_IN_KEY)
    # the training subjects simulated (subjects_as_trained): their between-subject sd also as
    # the mean over this many draws of as many episodes each as a subject has trials; one
    # draw is as noisy as the panel's trials, and it, not the model, decides many a cell
    # (1: one draw only)
    spread_draws: int = field(default=10, metadata=NOT_IN_KEY)

    def validate(self) -> None:
        require(self.episodes >= 2, "episodes", "must be >= 2")
        require(self.reference_panels >= 0, "reference_panels", "must be >= 0")
        require(self.spread_draws >= 1, "spread_draws", "must be >= 1")
        require(self.adaptive_episodes >= 2, "adaptive_episodes", "must be >= 2")
        require(self.recovery_episodes >= 1, "recovery_episodes", "must be >= 1")


@dataclass
class RewardConfig:
    """r = -(w P + (1 - w) J) over each decision chunk, P and J scaled to about [0, 1]."""

    w: Any = 0.65  # a float in [0, 1], or "auto": the Pareto analysis' choice
    # auto: Pareto scalers fitted on the store (cached); a pareto.json (its content is keyed,
    # not its path);
    # or none: the fixed scales below (P / effort_scale, J / jerk_scale)
    scalers: str = field(default="auto", metadata=NOT_IN_KEY)
    effort_scale: float = 2.0  # J (N m) per chunk mapped to 1, only with scalers=none
    jerk_scale: float = 1.0  # (m/s^3)^2 s per chunk mapped to 1, only with scalers=none
    # what P and J of a chunk are (the thesis' "cumulative sum of human effort and jerk after
    # every 40-time steps" reads both ways): the chunk's own (chunk) or the sums since the
    # episode's start (running); each with scalers fitted on the same kind of values
    accumulate: str = "chunk"
    time_cost: float = 0.0  # not in the thesis: added to every chunk before the episode ends,
    # in the reward only (the reported cost stays the thesis'). 0: the thesis' reward, which
    # does not mind a cart that is never parked (see README, "Layer two")
    # not in the thesis: charged once, at the chunk in which an episode reaches the time limit
    # unparked, in the reward only. 0: the thesis' reward
    unparked_penalty: float = field(default=0.0, metadata=KEY_UNLESS_DEFAULT)

    def validate(self) -> None:
        require_weight(self, "w", "auto")
        if self.w == "auto":
            require(self.scalers != "none", "w", "'auto' needs the Pareto analysis (scalers)")
        require(bool(self.scalers), "scalers", "auto, none or the path of a pareto.json")
        require_positive(self, "effort_scale", "jerk_scale")
        require(self.time_cost >= 0, "time_cost", f"must be >= 0, got {self.time_cost}")
        require(self.unparked_penalty >= 0, "unparked_penalty",
                f"must be >= 0, got {self.unparked_penalty}")  # fmt: skip
        require(self.accumulate in ("chunk", "running"), "accumulate",
                f"chunk or running, got '{self.accumulate}'")  # fmt: skip


# --------------------------------------------------------------------------- train
@dataclass
class TrainConfig:
    """The training loop around the agent (``python -m comanip.train``). Its selection fields
    shape the trained agent's ``best.pt`` and are in the agent's cache key."""

    resume: str = field(default="none", metadata=NOT_IN_KEY)  # checkpoints/last.pt to continue
    # collector batches between periodic checkpoints; 0 = final only
    checkpoint_every: int = field(default=50, metadata=NOT_IN_KEY)
    # training episodes between greedy validation evaluations (at the batch that crosses each
    # multiple); 0 = only the final policy is evaluated. Every evaluation is a candidate for
    # best.pt, the final policy included
    eval_every: int = 1000
    eval_episodes: int = 100  # validation episodes per evaluation
    # whom the validation evaluates: "panel", synthetic people of panel.seed + validation_offset
    # (neither the training panel nor the held-out test panel, fidelity.heldout_offset);
    # "train", the training person itself (on the validation seeds)
    validation: str = "panel"
    validation_offset: int = 200
    # best.pt: the lowest cost_trial among evaluations that park in >= this fraction (if none
    # does: the highest success, then the lowest cost)
    min_success: float = 0.95
    final_eval_episodes: int = 256  # the final comparison against agent=ann
    eval_seed_offset: int = 10000  # validation seeds = seed + this (never used in training)
    progress: bool = field(default=True, metadata=NOT_IN_KEY)

    def validate(self) -> None:
        require(bool(self.resume), "resume", "a checkpoint path or 'none'")
        require(self.checkpoint_every >= 0, "checkpoint_every", "must be >= 0")
        require(self.eval_every >= 0, "eval_every", "must be >= 0 (training episodes)")
        require_positive(self, "eval_episodes", "final_eval_episodes")
        require(self.validation in ("panel", "train"), "validation",
                f"panel or train, got '{self.validation}'")  # fmt: skip
        require(self.validation_offset != 0, "validation_offset",
                "must not be 0 (that is the training panel)")  # fmt: skip
        require(0.0 <= self.min_success <= 1.0, "min_success", "must be in [0, 1]")


# --------------------------------------------------------------------------- safety
@dataclass
class SafetyConfig:
    """The shield between every controller and the plant (comanip.sim.safety)."""

    enabled: bool = True
    rate_limit: float = 5.0  # |dG_H/dt| per second
    passivity: bool = True  # limit decreases of G_H while moving: dG/dt >= -(2 / tau) G
    passivity_relax: float = 1.0  # > 1 loosens the passivity bound by this factor
    v_moving: float = 0.005  # m/s: the passivity bound holds above this speed
    v_limit: float = 1.0  # m/s: stop the robot (v_ref = 0) for the episode above this
    force_range: float = 500.0  # N: a sensed |F_h| beyond it is a sensor fault
    velocity_range: float = 5.0  # m/s: a sensed |v| beyond it is a sensor fault
    fault_ramp: float = 1.0  # per second: G_H ramps towards G_nom during a fault
    max_fault_time: float = 0.2  # s of consecutive sensor faults before the robot stops

    def validate(self) -> None:
        require_positive(self, "rate_limit", "v_limit", "force_range", "velocity_range",
                         "fault_ramp", "max_fault_time")  # fmt: skip
        require(self.passivity_relax >= 1.0, "passivity_relax", "must be >= 1 (1 = the bound)")
        require(self.v_moving >= 0, "v_moving", "must be >= 0")


# --------------------------------------------------------------------------- faults
@dataclass
class FaultsConfig:
    """Sensor and actuator faults (comanip.sim.faults); all zero = off. ``level`` scales them."""

    level: float = 1.0
    force_noise: float = 0.0  # N, Gaussian, per tick
    force_bias: float = 0.0  # N, sd of a bias drawn per episode
    delay: int = 0  # ticks the sensed signals lag
    drop: float = 0.0  # probability a sample is lost (the last value is held)
    velocity_noise: float = 0.0  # m/s, Gaussian, per tick
    v_saturation: float = 0.0  # m/s: the robot's velocity command saturates; 0 = off

    def validate(self) -> None:
        for name in ("level", "force_noise", "force_bias", "velocity_noise", "v_saturation"):
            require(getattr(self, name) >= 0, name, "must be >= 0")
        require(self.delay >= 0, "delay", "must be >= 0")
        require(0.0 <= self.drop <= 1.0, "drop", "must be in [0, 1]")


# --------------------------------------------------------------------------- eval
@dataclass
class EvalConfig:
    episodes: int = 64  # per (controller, human, id) cell
    batch: int = 1024  # most episodes simulated at once
    traces: bool = True  # write per-tick traces of every episode
    confidence: float = 0.95
    # a grid of cells in one run (comanip.evaluation.comparison); empty lists: the configured one
    controllers: list[str] = field(default_factory=list)  # fixed_min|fixed_nom|fixed_max|ann|ddqn
    ids: list[int] = field(default_factory=list)
    humans: list[str] = field(default_factory=list)  # EVAL_HUMANS
    # whom the grid's DDQN agents train with (TRAIN_HUMANS): the learned person (the thesis,
    # and the reward study's choice on validation people with today's person, docs/results.md),
    # the training panel's synthetic people, or the population of both
    train_human: str = "cvae"
    fault_levels: list[float] = field(default_factory=list)  # scales the faults preset
    train_seeds: list[int] = field(default_factory=lambda: [0, 1, 2, 3, 4])  # ddqn, one agent each
    seed_offset: int = 20000  # a grid evaluates on seeds seed + this (never seen in training)
    bootstrap: int = 2000  # resamples for the intervals of a grid
    # w of the reported costs (cost_trial, cost_chunk): "reward" (the reward's w, so the agent
    # is scored on what it was trained for) or a number in [0, 1]; a reward study over w pins
    # it (conf/lever/w050.yaml) so that every lever is scored on the same primary cost
    w: Any = "reward"
    # the grid's missing agents are trained first, this many at a time (each in its own process
    # with cores / train_jobs torch threads); 1: one after another, in this process
    train_jobs: int = 1

    def validate(self) -> None:
        require(self.episodes >= 1, "episodes", f"must be >= 1, got {self.episodes}")
        require(self.train_jobs >= 1, "train_jobs", f"must be >= 1, got {self.train_jobs}")
        require(self.batch >= 1, "batch", "must be >= 1")
        require(0 < self.confidence < 1, "confidence", "must be in (0, 1)")
        for c in self.controllers:
            require(c in CONTROLLERS, "controllers", f"unknown controller '{c}', use {CONTROLLERS}")
        for i in self.ids:
            require(i in FITTS_IDS, "ids", f"unknown id {i}, use {FITTS_IDS}")
        for h in self.humans:
            require(h in EVAL_HUMANS, "humans",
                   f"unknown person '{h}', use {'|'.join(EVAL_HUMANS)}")  # fmt: skip
        require(self.train_human in TRAIN_HUMANS, "train_human",
                f"unknown person '{self.train_human}', use {'|'.join(TRAIN_HUMANS)}")  # fmt: skip
        for f in self.fault_levels:
            require(f >= 0, "fault_levels", "must be >= 0")
        require(len(self.train_seeds) >= 1, "train_seeds", "needs at least one seed")
        require(self.bootstrap >= 100, "bootstrap", "must be >= 100")
        require_weight(self, "w", "reward")


# --------------------------------------------------------------------------- paths
@dataclass
class PathsConfig:
    # COMANIP_CACHE if set, else the user's cache folder ($XDG_CACHE_HOME or ~/.cache)/comanip:
    # the same artifacts whatever folder a command runs from
    cache: str = "${comanip.cache:}"

    def validate(self) -> None:
        require(bool(self.cache), "cache", "must not be empty")


# --------------------------------------------------------------------------- data
CONDITIONS = ("min", "nom", "max")  # fixed-gain conditions of the thesis protocol
ALL_CONDITIONS = (*CONDITIONS, "adaptive")  # what a recorded trial may be


@dataclass
class DataConfig:
    store: str = "auto"  # auto: the artifact cache, keyed by the config that makes the store
    overwrite: bool = False  # replace an existing store at an explicit path

    def validate(self) -> None:
        require(bool(self.store), "store", "must be a path or 'auto'")


# --------------------------------------------------------------------------- deploy
@dataclass
class DeployConfig:
    controller: str = "auto"  # a runtime export (.npz); auto: built from the checkpoints
    duration: float = 20.0  # s of wall time at most (a trial also ends when it succeeds)
    sensor_timeout: float = 0.05  # s without a force sample before the watchdog stops
    watchdog: float = 0.024  # s a tick may overrun its deadline before the watchdog stops
    subject: int = 0  # written into the trial store
    condition: str = "adaptive"
    # best effort, restored after the loop (a notice says what the OS refused):
    realtime_priority: int = 80  # SCHED_FIFO priority of the loop thread; 0 keeps the default
    lock_memory: bool = True  # mlockall: no page faults inside the loop

    def validate(self) -> None:
        require_positive(self, "duration", "sensor_timeout", "watchdog")
        require(0 <= self.realtime_priority <= 99, "realtime_priority", "must be in [0, 99]")


# --------------------------------------------------------------------------- root
SECTIONS = (
    "plant", "task", "panel", "human", "intent", "schedule", "env", "reward", "agent", "eval",
    "logger", "paths", "data", "source", "split", "pareto", "fidelity", "train", "safety",
    "faults", "robot", "sensor", "deploy",
)  # fmt: skip


@dataclass
class Config:
    id: int = 6  # Fitts index of difficulty, 4 or 6
    seed: int = 0
    plant: PlantConfig = MISSING
    task: TaskConfig = MISSING
    panel: PanelConfig = MISSING
    human: Any = MISSING  # the components: one schema per option, beside its class
    intent: Any = MISSING
    schedule: ScheduleConfig = MISSING
    env: EnvConfig = MISSING
    reward: RewardConfig = field(default_factory=RewardConfig)
    pareto: ParetoConfig = field(default_factory=ParetoConfig)
    fidelity: FidelityConfig = field(default_factory=FidelityConfig)
    agent: Any = MISSING  # one schema per option (fixed, ann, ddqn)
    train: TrainConfig = field(default_factory=TrainConfig)
    safety: SafetyConfig = MISSING
    faults: FaultsConfig = MISSING
    robot: Any = MISSING  # sim | ur_rtde
    sensor: Any = MISSING  # sim | netft
    deploy: DeployConfig = field(default_factory=DeployConfig)
    eval: EvalConfig = MISSING
    logger: Any = MISSING
    paths: PathsConfig = MISSING
    data: DataConfig = field(default_factory=DataConfig)
    source: Any = MISSING  # one schema per option (synthetic, csv, store)
    split: SplitConfig = MISSING
    export: str | None = None  # collect: also write the store as CSV files into this folder
    sweep_dir: str | None = None  # report: the multirun folder to gather
    report_all: bool = False  # report: every column in the table, not only the swept keys and
    # the primary metrics

    def __post_init__(self) -> None:
        require(self.id in FITTS_IDS, "id", f"must be one of {FITTS_IDS}, got {self.id}")
        for name in SECTIONS:
            section = getattr(self, name)
            try:
                section.validate()
            except ConfigError as err:
                raise ConfigError(f"{name}.{err.key}", str(err).split(": ", 1)[1]) from None


# Registry: group -> option schema name -> dataclass (BenchMARL style). Tests walk it. The
# components' schemas (human, intent, agent, logger, source, robot, sensor) live beside their
# classes and enter it through @schema when comanip.components imports them.
SCHEMAS: dict[str, dict[str, type]] = {
    "plant": {"plant": PlantConfig},
    "task": {"task": TaskConfig},
    "panel": {"panel": PanelConfig},
    "schedule": {"schedule": ScheduleConfig},
    "env": {"env": EnvConfig},
    "eval": {"eval": EvalConfig},
    "safety": {"safety": SafetyConfig},
    "faults": {"faults": FaultsConfig},
    "paths": {"paths": PathsConfig},
    "split": {"split": SplitConfig},
}
COMPONENT_GROUPS = ("human", "intent", "agent", "logger", "source", "robot", "sensor")


def schema(group: str, name: str):
    """Class decorator: ``name`` becomes an option schema of ``group`` (``conf/<group>/*.yaml``
    start from ``/schema/<group>/<name>@_here_``). A component's schema has ``build``."""

    def register(cls: type) -> type:
        SCHEMAS.setdefault(group, {})[name] = cls
        ConfigStore.instance().store(group=f"schema/{group}", name=name, node=cls)
        return cls

    return register


def schema_of(node: DictConfig, key: str = "") -> type:
    """The dataclass a composed section was built from."""
    cls = OmegaConf.get_type(node)
    if cls is None or not hasattr(cls, "__dataclass_fields__"):
        raise ConfigError(key or "config", "is not a typed section (compose it from a schema)")
    return cls


def component(cfg: DictConfig, section: str) -> Any:
    """The checked schema object of a component section; ``.build(cfg, ...)`` makes the part."""
    schema_of(cfg[section], section)
    return OmegaConf.to_object(cfg[section])


_UNIQUE: dict[str, str] = {}


def unique_dir(base: str) -> str:
    """``base``, or ``base-2``, ``base-3``, ... : the first that this call could create.

    Creating the folder is the claim (``mkdir`` is atomic), so two runs started in the same
    second never share a run dir; the answer is kept for the process, as Hydra resolves the
    run dir more than once."""
    if base not in _UNIQUE:
        for k in range(1, 10_000):
            path = Path(base if k == 1 else f"{base}-{k}")
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                path.mkdir()
            except FileExistsError:
                continue
            _UNIQUE[base] = str(path)
            break
        else:
            raise ConfigError("hydra.run.dir", f"no free run dir next to {base}")
    return _UNIQUE[base]


def user_cache_dir() -> str:
    """``COMANIP_CACHE``, else ``$XDG_CACHE_HOME/comanip``, else ``~/.cache/comanip``."""
    if os.environ.get("COMANIP_CACHE"):
        return os.environ["COMANIP_CACHE"]
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return str(Path(base) / "comanip")


def register_configs() -> None:
    OmegaConf.register_new_resolver("comanip.unique", unique_dir, use_cache=True, replace=True)
    OmegaConf.register_new_resolver("comanip.cache", user_cache_dir, replace=True)
    cs = ConfigStore.instance()
    cs.store(name="config_schema", node=Config)
    for group, options in SCHEMAS.items():  # the components' own register when imported
        for name, schema in options.items():
            cs.store(group=f"schema/{group}", name=name, node=schema)


def _conf_dir() -> Path:
    from importlib.resources import files

    return Path(str(files("comanip.conf")))


def check_overrides(args: list[str]) -> None:
    """Before anything heavy: every override names a key of the config or a config group, and
    a group's options exist (``agnet=ddqn``, ``agent=dqn`` are one line naming the closest
    ones). Hydra's own flags, ``hydra.*`` and ``+``/``~`` overrides are left to Hydra."""
    from difflib import get_close_matches

    conf = _conf_dir()
    groups = {p.name for p in conf.iterdir() if p.is_dir() and not p.name.startswith("_")}
    known = set(Config.__dataclass_fields__) | groups | {"hydra"}
    for arg in args:
        if arg.startswith(("-", "+", "~")) or "=" not in arg:
            continue
        key, value = arg.split("=", 1)
        top = key.split(".")[0].split("@")[0]
        if top.split("/")[0] == "hydra":  # hydra.run.dir=..., hydra/launcher=joblib: Hydra's
            continue
        if top not in known:
            close = get_close_matches(top, sorted(known), n=1)
            hint = f"; did you mean {close[0]}?" if close else ""
            raise ConfigError(top, f"no such key or config group{hint}")
        if key == top and top in groups:
            options = sorted(p.stem for p in (conf / top).glob("*.yaml"))
            for option in _sweep_values(value):
                if option not in options and option != "null":
                    close = get_close_matches(option, options, n=1)
                    hint = f" (did you mean {close[0]}?)" if close else ""
                    raise ConfigError(top, f"no option '{option}'{hint}; the options: "
                                      f"{', '.join(options)}")  # fmt: skip


def _sweep_values(value: str) -> list[str]:
    """``a,b`` -> [a, b]; Hydra's sweep functions (``choice(...)``, ``range(...)``) -> []."""
    if "(" in value or value.startswith("["):
        return []
    return [v.strip() for v in value.split(",") if v.strip()]


def derive(cfg: DictConfig, **nodes: Any) -> DictConfig:
    """A copy of ``cfg`` with whole top-level nodes replaced (a dataclass becomes its typed
    node), for a stage that runs another stage's setup, e.g. the protocol under fixed gains."""
    out = cfg.copy()
    OmegaConf.set_struct(out, False)
    for key, value in nodes.items():
        out[key] = OmegaConf.structured(value) if hasattr(value, "__dataclass_fields__") else value
    OmegaConf.set_struct(out, True)
    return out


def validate(cfg: DictConfig) -> Config:
    """Turn a composed config into checked objects; raises :class:`ConfigError` naming the key."""
    view = cfg.copy()
    if "hydra" in view:  # present when the caller composed with return_hydra_config
        with_flag = OmegaConf.is_struct(view)
        OmegaConf.set_struct(view, False)
        view.pop("hydra")
        OmegaConf.set_struct(view, with_flag)
    return OmegaConf.to_object(view)


register_configs()
