"""The batched co-manipulation env: one TorchRL ``EnvBase``, one env step = one agent decision.

Inside ``_step`` the env runs ``env.decision_ticks`` control ticks at 125 Hz for all N episodes
at once. Each tick:

    K_HII = intent(window of sensed v, F_h)   (intent=none: 0)
    G_H   = schedule(I += c a K_HII dt)        (G_fixed pins it: a reset input, or the
                                             fixed-gain policy's output where none was given)
    G_H   = shield(G_H, sensed F_h, v)         bounds, rate, passivity, faults, velocity stop
    F_h   = human(x, v seen a reaction delay ago, G_H)
    x, v  = plant(G_H F_h)                     F_r from the cart's mass and rail friction; a bad
                                             force is held, a bad command latches a stop
    sensed F_h, v = faults(F_h, v)             what the controller sees next (faults=none: true)
    task: zone, hold, success, time limit;     effort and jerk accumulate

The agent observes the last ``env.obs_ticks`` ticks of (v, F_h, G_H, K_HII), picks a multiplier
index and is rewarded -(w P_s + (1 - w) J_s) over the chunk, P_s and J_s the chunk's effort and
jerk (or, with ``reward.accumulate=running``, the sums since the episode's start) through the
Pareto scalers (:func:`comanip.artifacts.scalers.make_reward`), minus ``reward.time_cost``
per chunk and ``reward.unparked_penalty`` once for an episode that times out unparked (both 0,
the thesis, by default). Per episode the env also
reports the means of P_s and J_s over its chunks and their cost (``episode_*``). Episodes
that end mid-chunk stop counting (their state keeps evolving but nothing of it is recorded or
rewarded); TorchRL resets them through ``"_reset"``.
"""

from __future__ import annotations

import functools
import math
import os
import secrets
from pathlib import Path

import torch
from omegaconf import DictConfig
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from comanip.artifacts.scalers import make_reward
from comanip.config import ConfigError
from comanip.humans.base import Person, make_human
from comanip.intent.estimator import make_intent
from comanip.sim.faults import make_faults
from comanip.sim.metrics import JerkMeter
from comanip.sim.observation import OBS_CHANNELS, obs_size
from comanip.sim.plant import make_plant
from comanip.sim.safety import make_shield
from comanip.sim.schedule import make_schedule
from comanip.sim.task import Task, zone_width

TRACE_KEYS = ("x", "v", "F_h", "F_r", "G_H", "K_HII", "d2t")


def measured_tick(env: CoManipEnv, sim: dict, noise: torch.Tensor | None, P: torch.Tensor,
                  J: torch.Tensor) -> torch.Tensor:  # fmt: skip
    """One tick of every episode: the chunk's effort ``P`` and jerk ``J`` grow by the active
    episodes' share; returns the tick's observation row (what the sensors say, in
    OBS_CHANNELS' order). A free function of the env, not a method: compiled once
    (``compiled_ticks``), Dynamo guards on what the tick reads, not on which env it is, so a
    new env of the same setup and size reuses the graph."""
    active = ~sim["done"]
    env._tick(sim, active, noise)
    a = active.float()
    dP = (sim["F_h"] * sim["v"]).abs() * env.dt
    P += dP * a
    J += env.jerk_meter.step(sim["v"]) * a
    return torch.stack((sim["v_sensed"], sim["F_sensed"], sim["G_H"], sim["K_HII"]), -1)


def measured_ticks(env: CoManipEnv, sim: dict, noise: torch.Tensor, P: torch.Tensor,
                   J: torch.Tensor) -> torch.Tensor:  # fmt: skip
    """``len(noise)`` ticks in a row (``noise`` [ticks, noise_dims, N]: each tick's draws);
    their observation rows ``[N, ticks, channels]``. What ``compiled_ticks`` compiles: Dynamo
    unrolls the loop, so Inductor fuses across ticks."""
    return torch.stack([measured_tick(env, sim, draws, P, J) for draws in noise.unbind(0)], 1)


RECOMPILE_LIMIT = 64  # graphs per process: one per setup (person, estimator, recording) and size


@functools.cache
def compiled_ticks():
    """``measured_ticks`` under ``torch.compile``, made once per process on first use
    (importing Dynamo costs a second, which an eager run should not pay). Dynamo's default of
    8 graphs a function would silently run later setups eagerly (a process evaluating several
    people and batch sizes needs more), hence the higher limit."""
    import torch._dynamo

    limit = torch._dynamo.config.recompile_limit
    torch._dynamo.config.recompile_limit = max(limit, RECOMPILE_LIMIT)
    return torch.compile(measured_ticks)


def graph_ticks(decision_ticks: int, compile_ticks: int) -> int:
    """Ticks per compiled graph: the largest divisor of a decision's ticks up to
    ``env.compile_ticks``, so every graph of every decision has the same length (one graph)."""
    return max(k for k in range(1, min(compile_ticks, decision_ticks) + 1)
               if decision_ticks % k == 0)  # fmt: skip


def plain(td: TensorDictBase) -> dict:
    """A nested dict holding the same tensors as ``td`` (no copy). A tick reads and writes
    ~130 entries; a dict's are ~100 times cheaper than a TensorDict's checked ones, and the
    tick's modules only index their inputs, so they run on either."""
    return {k: plain(v) if isinstance(v, TensorDictBase) else v for k, v in td.items()}


def store(td: TensorDictBase, view: dict) -> None:
    """Put the entries a tick replaced in ``view`` back into ``td`` (in-place changes are
    already there: the tensors are shared)."""
    for k, v in view.items():
        if isinstance(v, dict):
            store(td[k], v)
        elif td.get(k) is not v:
            td.set(k, v)

class CoManipEnv(EnvBase):
    batch_locked = True

    def __init__(
        self,
        cfg: DictConfig,
        batch_size: int | None = None,
        *,
        record: bool | None = None,
        seed: int | None = None,
    ):
        # batch_size None: one env with batch_size [] (TorchRL's single-env convention); the
        # simulation inside is the same, at N = 1
        self.unbatched = batch_size is None
        super().__init__(batch_size=torch.Size([] if self.unbatched else [batch_size]),
                         device="cpu")  # fmt: skip
        self.cfg = cfg
        self.n = 1 if self.unbatched else int(batch_size)
        self.dt = float(cfg.plant.dt)
        self.plant = make_plant(cfg)
        self.task = Task(cfg.task.D, cfg.task.hold_time, cfg.task.time_limit, self.dt)
        self.human: Person = make_human(cfg, self.dt)
        self.intent = make_intent(cfg)
        self.needs_window = bool(getattr(self.intent, "needs_window", False))
        self.window = int(cfg.intent.window)
        self.schedule = make_schedule(cfg)
        self.shield = make_shield(cfg)
        self.faults = make_faults(cfg)
        self.v_saturation = float(self.faults.levels.v_saturation) or None
        self.multipliers = torch.tensor(list(cfg.env.multipliers), dtype=torch.float32)
        self.compiled = bool(cfg.env.get("compile", False))
        self.noise_dims = int(getattr(self.human, "noise_dims", 0))
        if self.compiled:
            self._prepare_compile(cfg)
        self.decision_ticks = int(cfg.env.decision_ticks)
        self.graph_ticks = graph_ticks(self.decision_ticks, int(cfg.env.get("compile_ticks", 1)))
        self.obs_ticks = int(cfg.env.obs_ticks)
        self.record = bool(cfg.env.record if record is None else record)
        self.max_ticks = self.task.limit_ticks
        self.max_steps = math.ceil(self.max_ticks / self.decision_ticks)
        self.reward = make_reward(cfg)
        self.default_id = float(cfg.id)
        self.default_G_fixed = float("nan")  # adaptive unless a reset input pins G_H
        self.rng = torch.Generator()
        # seed None: fresh entropy, so copies (SerialEnv, ParallelEnv) differ; env.set_seed(s)
        # or seed=s reproduces (the commands pass cfg.seed)
        self.seed = int(secrets.randbits(63) if seed is None else seed)
        self._set_seed(self.seed)
        self._make_specs()
        self._allocate()
        self._laid_out = False  # has a decision run (see _decide)
        self.noise_stream = None  # each episode's stream of the person's draws (``_streams``)

    def _prepare_compile(self, cfg: DictConfig) -> None:
        """A compiled tick hands the person its draws; Inductor's kernels go to the cache dir
        (not /tmp) unless the user chose a place for them."""
        if self.noise_dims < 1:
            raise ConfigError("env.compile", (
                f"the person {type(self.human).__name__} takes no up-front draws (no "
                "noise_dims, comanip.humans.base): set env.compile=false"))  # fmt: skip
        os.environ.setdefault("TORCHINDUCTOR_CACHE_DIR", str(Path(cfg.paths.cache) / "inductor"))

    # ------------------------------------------------------------------ specs and state
    def _make_specs(self) -> None:
        self._batched_specs()
        if self.unbatched:  # the same specs without the leading dimension of 1
            self.observation_spec = self.observation_spec.squeeze(0)
            self.action_spec = self.action_spec.squeeze(0)
            self.reward_spec = self.reward_spec.squeeze(0)
            self.done_spec = self.done_spec.squeeze(0)

    def _batched_specs(self) -> None:
        n = self.n
        shape = (n,)
        self.observation_spec = Composite(
            obs=Unbounded(shape=(n, obs_size(self.cfg))),
            G_H=Bounded(self.cfg.plant.G_min, self.cfg.plant.G_max, shape=shape),
            K_HII=Bounded(-1.0, 1.0, shape=shape),
            d2t=Unbounded(shape=shape),
            P=Unbounded(shape=shape),
            J=Unbounded(shape=shape),
            tick=Unbounded(shape=shape, dtype=torch.int64),
            success=Categorical(2, shape=shape, dtype=torch.bool),
            episode_effort_scaled=Unbounded(shape=shape),
            episode_jerk_scaled=Unbounded(shape=shape),
            episode_cost=Unbounded(shape=shape),
            episode_return=Unbounded(shape=shape),
            episode_chunks=Unbounded(shape=shape, dtype=torch.int64),
            shape=torch.Size([n]),
        )
        self.action_spec = Categorical(len(self.multipliers), shape=shape)
        self.reward_spec = Unbounded(shape=(n, 1))
        flag = Categorical(2, shape=(n, 1), dtype=torch.bool)
        self.done_spec = Composite(
            done=flag.clone(),
            terminated=flag.clone(),
            truncated=flag.clone(),
            shape=torch.Size([n]),
        )

    def _allocate(self) -> None:
        n = self.n
        z = torch.zeros(n)
        self.sim = TensorDict(
            {
                "x": z.clone(), "v": z.clone(), "a": z.clone(), "F_h": z.clone(),
                "F_r": z.clone(), "G_H": torch.full((n,), float(self.cfg.plant.G_nom)),
                "K_HII": z.clone(), "intent_probs": torch.full((n, 3), 1.0 / 3.0),
                "intent_window": torch.zeros(n, self.window if self.needs_window else 1, 2),
                "I": z.clone(), "multiplier": torch.ones(n),
                "G_fixed": torch.full((n,), self.default_G_fixed),
                "tick": torch.zeros(n, dtype=torch.long),
                "human": self.human.initial_state(n),
                "shield": self.shield.initial_state(n),
                "faults": self.faults.initial_state(n),
                "F_sensed": z.clone(), "v_sensed": z.clone(),
                "subject": torch.zeros(n, dtype=torch.long),
                "fitts_id": torch.full((n,), self.default_id),
                "effort": z.clone(), "jerk": z.clone(),
                "effort_scaled": z.clone(), "jerk_scaled": z.clone(),
                "chunks": torch.zeros(n, dtype=torch.long),
                "done": torch.zeros(n, dtype=torch.bool),
                "success": torch.zeros(n, dtype=torch.bool),
            },
            batch_size=[n],
        )  # fmt: skip
        self.plant_state = self.plant.initial_state(n)
        self.task_state = self.task.initial_state(n, self.sim["fitts_id"])
        self.jerk_meter = JerkMeter(n, self.dt, self.cfg.env.jerk_cutoff)
        self.chunk = torch.zeros(n, self.decision_ticks, len(OBS_CHANNELS))
        if self.record:
            self.traces = {k: torch.zeros(n, self.max_ticks + 1) for k in TRACE_KEYS}

    def _set_seed(self, seed: int | None) -> None:
        self.rng.manual_seed(int(seed) if seed is not None else 0)

    # ------------------------------------------------------------------ reset
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        with torch.inference_mode():  # see _step
            return self._start(tensordict).clone()

    def _start(self, tensordict: TensorDictBase | None) -> TensorDictBase:
        """Start the episodes that ``tensordict["_reset"]`` names (all without it)."""
        mask = torch.ones(self.n, dtype=torch.bool)
        if tensordict is not None and "_reset" in tensordict:
            mask = tensordict["_reset"].reshape(self.n).clone()
        subject, fitts_id, G_fixed, x0 = self._episode_inputs(tensordict, mask)
        self._streams(tensordict, mask)  # (checked before any state changes)
        G_H0 = torch.where(
            torch.isnan(G_fixed), torch.full_like(G_fixed, self.cfg.plant.G_nom), G_fixed
        )
        self._clear(mask, subject, fitts_id, G_fixed, G_H0)
        self.sim["x"][mask] = x0
        self.plant.reset_state(self.plant_state, mask, x0)
        self.task.reset_state(self.task_state, mask, zone_width(self.task.D, fitts_id))
        self.human.reset(self.sim["human"], mask, subject, fitts_id, G_H0, self.rng, x0)
        self.shield.reset(self.sim["shield"], mask, G_H0)
        self.faults.reset(self.sim["faults"], mask, self.rng)
        self.jerk_meter.reset(mask)
        self.chunk[mask] = 0.0
        self.chunk[mask, :, 2] = G_H0[:, None]
        if self.record:
            for buf in self.traces.values():
                buf[mask] = 0.0
        out = self._output(torch.zeros(self.n), mask_done=self.sim["done"])
        del out["reward"]  # TorchRL: no reward at reset
        return out

    def _episode_inputs(self, tensordict: TensorDictBase | None, mask: torch.Tensor):
        """The reset inputs of the starting episodes: ``subject`` (default: drawn), ``fitts_id``
        (default: cfg.id), ``G_fixed`` (default NaN: the adaptive schedule) and ``x0``, where
        the cart starts at rest (default 0: the start of the reach); ``noise_stream`` is read
        by ``_streams``."""
        n, m = self.n, int(mask.sum())

        def pick(key: str, default: torch.Tensor) -> torch.Tensor:
            if tensordict is not None and key in tensordict:
                return tensordict[key].reshape(n)[mask].to(default.dtype)
            return default

        subject = pick(
            "subject", torch.randint(self.human.n_subjects, (m,), generator=self.rng)
        ).long()
        if m and (int(subject.max()) >= self.human.n_subjects or int(subject.min()) < 0):
            raise ValueError(f"subject must be in [0, {self.human.n_subjects})")
        fitts_id = pick("fitts_id", torch.full((m,), self.default_id))
        G_fixed = pick("G_fixed", torch.full((m,), self.default_G_fixed))
        return subject, fitts_id, G_fixed, pick("x0", torch.zeros(m))

    def _clear(self, mask, subject, fitts_id, G_fixed, G_H0) -> None:
        """The env's own per-episode state of the starting episodes, at rest."""
        sim = self.sim
        sim["subject"][mask] = subject
        sim["fitts_id"][mask] = fitts_id
        sim["G_fixed"][mask] = G_fixed
        sim["G_H"][mask] = G_H0
        for key in ("x", "v", "a", "F_h", "F_r", "K_HII", "I", "effort", "jerk", "effort_scaled",
                    "jerk_scaled", "chunks", "F_sensed", "v_sensed"):  # fmt: skip
            sim[key][mask] = 0
        sim["intent_probs"][mask] = 1.0 / 3.0
        sim["intent_window"][mask] = 0.0
        sim["multiplier"][mask] = 1.0
        sim["tick"][mask] = 0
        sim["done"][mask] = False
        sim["success"][mask] = False

    # ------------------------------------------------------------------ step
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        # a tick is ~370 tiny tensor ops: without autograd's bookkeeping each costs ~20 % less;
        # the clone hands the caller ordinary tensors, which it may change in place
        with torch.inference_mode():
            return self._decide(tensordict).clone()

    def _decide(self, tensordict: TensorDictBase) -> TensorDictBase:
        """One decision: the multiplier the action picks, held for ``decision_ticks`` ticks."""
        sim = plain(self.sim)  # the chunk's ticks index plain dicts: a TensorDict's get/set
        action = tensordict["action"].reshape(self.n).long()
        sim["multiplier"] = self.multipliers[action]
        if "G_fixed" in tensordict:  # a fixed-gain policy pins G_H where no reset did
            asked = tensordict["G_fixed"].reshape(self.n).to(sim["G_fixed"].dtype)
            sim["G_fixed"] = torch.where(sim["G_fixed"].isnan(), asked, sim["G_fixed"])
        counted = (~sim["done"]).float()  # a finished episode's chunks cost nothing
        P = torch.zeros(self.n)
        J = torch.zeros(self.n)
        if self.compiled and self._laid_out:
            self._compiled_decision(sim, P, J)
        else:
            # an env's first decision runs eagerly even when compiled: it leaves the state
            # laid out as every later tick finds it (inference tensors, the robot state's
            # strided columns), so one graph serves them all instead of one more per env
            for j in range(self.decision_ticks):
                self.chunk[:, j] = measured_tick(self, sim, self._draws(), P, J)
            self._laid_out = True
        sim["effort"] += P
        sim["jerk"] += J
        if self.reward.running:  # the sums since the episode's start, not the chunk's own
            Ps, Js = self.reward.scaled(sim["effort"], sim["jerk"])
        else:
            Ps, Js = self.reward.scaled(P, J)
        sim["effort_scaled"] += Ps * counted
        sim["jerk_scaled"] += Js * counted
        sim["chunks"] += counted.long()
        cost = (self.reward.combine(Ps, Js) + self.reward.time_cost) * counted
        timed_out = counted.bool() & sim["done"] & ~sim["success"]  # in this chunk, unparked
        cost = cost + self.reward.unparked_penalty * timed_out.float()
        store(self.sim, sim)
        return self._output(-cost, mask_done=sim["done"], P=P, J=J)

    def _streams(self, tensordict: TensorDictBase | None, mask: torch.Tensor) -> None:
        """The reset input ``noise_stream`` of the starting episodes: episodes of one stream take
        the same draws of the person each tick (common random numbers, on which the identity
        search compares its candidates); an episode started without one has its own again."""
        given = tensordict is not None and "noise_stream" in tensordict
        if not given and self.noise_stream is None:
            return
        if self.noise_dims < 1:
            raise ValueError(f"noise_stream: the person {type(self.human).__name__} takes no "
                             "up-front draws (no noise_dims, comanip.humans.base)")  # fmt: skip
        own = torch.arange(self.n)
        stream = tensordict["noise_stream"].reshape(self.n)[mask].long() if given else own[mask]
        if stream.numel() and (int(stream.min()) < 0 or int(stream.max()) >= self.n):
            raise ValueError(f"noise_stream must be in [0, {self.n}): one of this env's episodes")
        if self.noise_stream is None:
            self.noise_stream = own
        self.noise_stream[mask] = stream

    def _draws(self, ticks: int | None = None) -> torch.Tensor | None:
        """The person's draws from here, ``[noise_dims, N]`` a tick (``[ticks, ...]`` for
        several), when the tick is compiled (Dynamo cannot trace a draw from the env's
        generator) or episodes share streams (``_streams``). None: the person draws its own."""
        if not self.compiled and self.noise_stream is None:
            return None
        shape = (self.noise_dims, self.n) if ticks is None else (ticks, self.noise_dims, self.n)
        draws = torch.randn(shape, generator=self.rng)
        return draws if self.noise_stream is None else draws[..., self.noise_stream]

    def _compiled_decision(self, sim: dict, P: torch.Tensor, J: torch.Tensor) -> None:
        """The decision's ticks through the compiled graph, ``graph_ticks`` at a time."""
        k = self.graph_ticks
        run = compiled_ticks()
        for j in range(0, self.decision_ticks, k):
            self.chunk[:, j : j + k] = run(self, sim, self._draws(k), P, J)

    def _tick(self, sim: dict, active: torch.Tensor, noise: torch.Tensor | None = None) -> None:
        """One tick of every episode on the plain view of the env's state (see ``plain``);
        ``noise``: the person's draws of this tick (a compiled tick), else it draws its own."""
        self.intent(sim)
        self.schedule(sim)
        sim["G_H"], _ = self.shield(sim["shield"], sim["G_H"], sim["F_sensed"], sim["v_sensed"])
        if noise is None:
            self.human(sim, gen=self.rng)
        else:
            self.human(sim, gen=self.rng, noise=noise)
        x, v, a = self._actuate(sim["shield"], sim["F_h"], sim["G_H"])
        sim["x"], sim["v"], sim["a"] = x, v, a
        sim["F_r"] = self.plant.robot_force(sim["F_h"], v, a)
        sim["F_sensed"], sim["v_sensed"] = self.faults(sim["faults"], sim["F_h"], v, self.rng)
        if self.needs_window:  # the estimator sees (v, F_h) up to the last completed tick
            latest = torch.stack((sim["v_sensed"], sim["F_sensed"]), -1)[:, None]
            sim["intent_window"] = torch.cat((sim["intent_window"][:, 1:], latest), 1)
        tick = sim["tick"]
        success, truncated = self.task.update(self.task_state, x, tick, active)
        if self.record:
            col = torch.where(active, tick, torch.full_like(tick, self.max_ticks))[:, None]
            d2t = self.task.d2t(x)
            for key in TRACE_KEYS:
                value = d2t if key == "d2t" else sim[key]
                self.traces[key].scatter_(1, col, value[:, None])
        sim["tick"] = tick + active.long()
        sim["success"] |= success & active
        sim["done"] |= (success | truncated) & active

    def _actuate(self, shield: dict, F_h: torch.Tensor, G_H: torch.Tensor):
        """Force -> admittance -> velocity command -> robot, through the shield's guards: a
        bad force sample never enters the admittance, a bad command never reaches the robot."""
        v_ref = self.plant.admittance(self.plant_state, G_H * self.shield.admit(shield, F_h))
        v_ref, stop = self.shield.command(shield, v_ref)
        v_ref = self.plant.halt(self.plant_state, v_ref, stop)
        if self.v_saturation is not None:
            v_ref = v_ref.clamp(-self.v_saturation, self.v_saturation)
        return self.plant.step_robot(self.plant_state, v_ref)

    def _output(self, reward: torch.Tensor, mask_done: torch.Tensor,
                P: torch.Tensor | None = None,
                J: torch.Tensor | None = None) -> TensorDict:  # fmt: skip
        sim = self.sim
        obs = self.chunk[:, -self.obs_ticks :, :].reshape(self.n, -1).clone()
        success = sim["success"].clone()
        chunks = sim["chunks"].clamp_min(1).float()
        Ps, Js = sim["effort_scaled"] / chunks, sim["jerk_scaled"] / chunks
        truncated = mask_done & ~success
        out = TensorDict(
            {
                "obs": obs,
                "G_H": sim["G_H"].clone(),
                "K_HII": sim["K_HII"].clone(),
                "d2t": self.task.d2t(sim["x"]),
                "P": torch.zeros(self.n) if P is None else P,
                "J": torch.zeros(self.n) if J is None else J,
                "tick": sim["tick"].clone(),
                "success": success,
                "episode_effort_scaled": Ps,
                "episode_jerk_scaled": Js,
                "episode_cost": self.reward.combine(Ps, Js),
                "episode_return": -self.reward.combine(sim["effort_scaled"], sim["jerk_scaled"])
                - self.reward.time_cost * sim["chunks"]
                - self.reward.unparked_penalty * (sim["done"] & ~sim["success"]).float(),
                "episode_chunks": sim["chunks"].clone(),
                "reward": reward[:, None],
                "done": mask_done.clone()[:, None],
                "terminated": (mask_done & success)[:, None],
                "truncated": truncated[:, None],
            },
            batch_size=[self.n],
        )
        return out.squeeze(0) if self.unbatched else out

    # ------------------------------------------------------------------ analysis helpers
    def episode_info(self) -> dict[str, torch.Tensor]:
        """Per-entry facts of the current episodes (for evaluation rows and stores)."""
        ts = self.task_state
        return {
            "subject": self.sim["subject"].clone(),
            "fitts_id": self.sim["fitts_id"].clone(),
            "G_fixed": self.sim["G_fixed"].clone(),
            "W": ts["W"].clone(),
            "length": self.sim["tick"].clone(),
            "success": self.sim["success"].clone(),
            "overshoots": ts["overshoots"].clone(),
            "effort": self.sim["effort"].clone(),
            "jerk": self.sim["jerk"].clone(),
            "shield_clips": self.sim["shield", "clips"].clone(),
            "shield_faults": self.sim["shield", "faults"].clone(),
            "shield_stops": self.sim["shield", "stops"].clone(),
        }

    def trace_arrays(self) -> dict[str, torch.Tensor]:
        if not self.record:
            raise RuntimeError("traces need env.record=true (or make_env(..., record=True))")
        return {k: v[:, : self.max_ticks] for k, v in self.traces.items()}


def make_env(cfg: DictConfig, batch_size: int | None = None, *, record: bool | None = None,
             seed: int | None = None) -> CoManipEnv:  # fmt: skip
    """The env for a composed, resolved config: ``batch_size`` episodes at once (None: a single
    env with ``batch_size=[]``); ``seed`` its generator (None: fresh entropy)."""
    return CoManipEnv(cfg, batch_size=batch_size, record=record, seed=seed)
