"""Train the second layer (ANN + DDQN): ``python -m comanip.train agent=ddqn id=6``.

Read top to bottom: prerequisites resolve themselves (the trial store, the intent estimator,
the C-VAE person and the Pareto scalers, each cached by the hash of what made it), then

    env       = CoManipEnv(agent.envs episodes at once)      intent + schedule inside, 125 Hz
    policy    = ObservationNorm >> QValueActor(MLP)          greedy, what gets evaluated
    explore   = policy >> EGreedyModule                      what the collector runs
    loss      = DQNLoss(double_dqn=True, delay_value=True)   + HardUpdate of the target
    collector = Collector(env, explore)                      reset at every batch
    buffer    = TensorDictReplayBuffer(LazyTensorStorage(agent.memory))

and each collector batch: count finished episodes (epsilon decays and the target syncs per
episode, as the thesis does), extend the buffer, take ``agent.updates_per_batch`` gradient
steps, log, evaluate greedily on the validation people every ``train.eval_every`` episodes
(and at the end) and keep the best policy, checkpoint. The collector resets every episode at
the start of each batch, so a checkpoint between batches holds the whole state (networks,
optimizer, buffer, counters, RNG) and ``train.resume`` continues a run exactly.

Writes into the run dir: ``checkpoints/`` (periodic ``last.pt``, ``final.pt`` and ``best.pt``:
the policy with the lowest ``cost_trial`` among the validation evaluations that park in at
least ``train.min_success`` of episodes), ``logs/`` (the logger's), ``validation.csv`` (the
learning curve), ``train_metrics.json`` (episodes, wall time, the selection, the final policy
against ``agent=ann`` on the same held-out seeds).
"""

from __future__ import annotations

import copy
import logging
import math
import time
from contextlib import nullcontext
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import Categorical, LazyTensorStorage, TensorDictReplayBuffer
from torchrl.modules import EGreedyModule
from torchrl.objectives import DQNLoss, HardUpdate

from comanip.agents.policies import (
    PRECISIONS,
    AnnAgentConfig,
    fit_obs_norm,
    make_ddqn_policy,
    policy_manifest,
)
from comanip.artifacts.checkpoints import CheckpointError, load_checkpoint, save_checkpoint
from comanip.config import ConfigError, derive, validate
from comanip.episodes.env import make_env
from comanip.episodes.rollout import measure, run_episodes
from comanip.humans.parametric import ParametricHumanConfig
from comanip.loggers import close_logger, log_row, make_logger
from comanip.progress import Progress
from comanip.sim.metrics import mean_ci
from comanip.utils import atomic_write, csv_text, seed_everything, write_json

log = logging.getLogger(__name__)
BUFFER_KEYS = ("obs", "action", ("next", "obs"), ("next", "reward"), ("next", "done"),
               ("next", "terminated"))  # fmt: skip


@dataclass
class Counters:
    episodes: int = 0  # finished training episodes
    frames: int = 0  # decisions collected
    batches: int = 0
    updates: int = 0


@dataclass
class Selection:
    """The validation evaluations so far (the learning curve) and the best of them."""

    curve: list[dict]
    best: dict | None = None

    def offer(self, record: dict, min_success: float) -> bool:
        """Add an evaluation; True if it is the new best."""
        self.curve.append(record)
        if self.best is None or rank(record, min_success) < rank(self.best, min_success):
            self.best = record
            return True
        return False


def rank(record: dict, min_success: float) -> tuple:
    """Lower is better: parking policies (success >= min_success) by cost_trial first; then
    the others by success, then cost (so a best.pt exists even if no evaluation parks)."""
    parks = record["success"] >= min_success
    return (0, 0.0, record["cost_trial"]) if parks else (1, -record["success"],
                                                         record["cost_trial"])  # fmt: skip


# --------------------------------------------------------------------------- factories
def make_parts(cfg: DictConfig, env):
    """(policy, explore, loss, target updater, optimizer) for ``agent=ddqn``."""
    a = cfg.agent
    policy = make_ddqn_policy(cfg).to(device_of(cfg))  # before the loss clones its parameters
    n_actions = len(cfg.env.multipliers)
    egreedy = EGreedyModule(Categorical(n_actions), eps_init=float(a.eps_init),
                            eps_end=float(a.eps_end), annealing_num_steps=1)  # fmt: skip
    explore = TensorDictSequential(policy, egreedy)
    loss = DQNLoss(policy, action_space=Categorical(n_actions), double_dqn=True,
                   delay_value=True, loss_function="l2")  # fmt: skip
    loss.make_value_estimator(gamma=float(a.gamma))
    # HardUpdate copies when its counter reaches the interval, i.e. every interval + 1 steps;
    # it is stepped once per finished episode
    target = HardUpdate(loss, value_network_update_interval=int(a.target_sync_episodes) - 1)
    # fused: one kernel for the whole parameter list (CPU and CUDA), the same Adam
    optim = torch.optim.Adam(loss.parameters(), lr=float(a.lr), fused=True)
    return policy, explore, loss, target, optim


def device_of(cfg: DictConfig) -> torch.device:
    """The networks' device; ``agent.device=cuda`` without a GPU is a config error."""
    device = torch.device(str(cfg.agent.device))
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError("agent.device", f"is '{device}' but torch sees no CUDA device "
                          f"(torch {torch.__version__}); use agent.device=cpu")  # fmt: skip
    return device


def autocast(cfg: DictConfig, device: torch.device):
    """The update's mixed precision: bf16 autocast of the networks' matmuls, or nothing."""
    if str(cfg.agent.precision) == "bf16":
        return torch.autocast(device.type, dtype=torch.bfloat16)
    return nullcontext()


def sync_buffers(loss: DQNLoss) -> None:
    """Copy the online network's buffers (the observation normalizer) into the target network:
    the loss cloned them at construction and HardUpdate syncs parameters only; a target that
    kept the unfitted normalizer read raw observations and drove the Q-values to diverge."""
    online = loss.value_network_params.flatten_keys("/")
    target = loss.target_value_network_params.flatten_keys("/")
    for key in ("module/0/loc", "module/0/scale"):
        target[key].data.copy_(online[key].data)


def make_buffer(cfg: DictConfig, device: torch.device | str = "cpu") -> TensorDictReplayBuffer:
    storage = LazyTensorStorage(int(cfg.agent.memory), device=device)
    return TensorDictReplayBuffer(storage=storage, batch_size=int(cfg.agent.batch_size))


def steps_per_batch(cfg: DictConfig, env) -> int:
    """Decisions per episode slot in a batch: at least the longest episode, since the
    collector resets every slot at the start of a batch (a shorter batch would cut episodes
    before they end, and never count them)."""
    steps = int(cfg.agent.steps_per_batch) or env.max_steps
    if steps < env.max_steps:
        raise ConfigError("agent.steps_per_batch", f"must be 0 or >= {env.max_steps} (the "
                          f"longest episode in decisions), got {steps}")  # fmt: skip
    return steps


def make_collector(env, explore, cfg: DictConfig, device: torch.device | str = "cpu") -> Collector:
    frames = int(cfg.agent.envs) * steps_per_batch(cfg, env)
    return Collector(env, explore, frames_per_batch=frames, total_frames=-1,
                     reset_at_each_iter=True, auto_register_policy_transforms=False,
                     policy_device=device, env_device="cpu", storing_device=device)  # fmt: skip


def epsilon(cfg: DictConfig, episodes: int) -> float:
    """The thesis' per-episode decay: eps_init decay^episodes, floored at eps_end."""
    a = cfg.agent
    return max(float(a.eps_end), float(a.eps_init) * float(a.eps_decay) ** episodes)


# --------------------------------------------------------------------------- checkpoints
def save_training(path: Path, cfg, policy, loss, target, optim, buffer, counters, env,
                  selection: Selection) -> Path:  # fmt: skip
    """Everything a resumed run needs, as tensors and numbers (loaded with weights_only)."""
    state = {f"policy/{k}": v.cpu() for k, v in policy.state_dict().items()}
    params = loss.target_value_network_params.flatten_keys("/")
    state.update({f"target/{k}": v.detach().cpu().clone() for k, v in params.items()})
    state["buffer"] = buffer.state_dict()  # storage, writer and sampler, as TorchRL keeps them
    state["optimizer"] = optim.state_dict()
    state["counters"] = {f.name: getattr(counters, f.name) for f in fields(Counters)}
    state["target_counter"] = int(target.counter)
    state["selection"] = {"curve": selection.curve, "best": selection.best}
    state["rng/torch"] = torch.get_rng_state()
    state["rng/env"] = env.rng.get_state()
    manifest = policy_manifest(cfg) | {"config_yaml": OmegaConf.to_yaml(cfg, resolve=True)}
    return save_checkpoint(path, "agent", state, manifest)


def save_policy(path: Path, cfg, policy, record: dict) -> Path:
    """The greedy policy alone (what evaluation loads), with the evaluation that chose it."""
    state = {f"policy/{k}": v.detach().cpu().clone() for k, v in policy.state_dict().items()}
    manifest = policy_manifest(cfg) | {"selected": record}
    return save_checkpoint(path, "agent", state, manifest)


def load_training(path, cfg, policy, loss, target, optim, buffer, counters, env,
                  selection: Selection) -> None:  # fmt: skip
    state, manifest = load_checkpoint(path, "agent")
    want = policy_manifest(cfg)["config"]
    if manifest.get("config") != want:
        raise CheckpointError(f"train.resume: {path} was made for another agent "
                              f"({manifest.get('config')} vs {want})")  # fmt: skip
    if "optimizer" not in state:
        raise CheckpointError(f"train.resume: {path} holds no training state")
    policy.load_state_dict({k[7:]: v for k, v in state.items() if k.startswith("policy/")})
    params = loss.target_value_network_params.flatten_keys("/")
    for k in params.keys():  # noqa: SIM118 (a TensorDict: keys() is the API)
        params[k].data.copy_(state[f"target/{k}"])
    optim.load_state_dict(state["optimizer"])
    buffer.load_state_dict(state["buffer"])
    for k, v in state["counters"].items():
        setattr(counters, k, int(v))
    target.counter = int(state["target_counter"])
    selection.curve, selection.best = list(state["selection"]["curve"]), state["selection"]["best"]
    torch.set_rng_state(state["rng/torch"])
    env.rng.set_state(state["rng/env"])


# --------------------------------------------------------------------------- evaluation
def evaluate_policy(cfg: DictConfig, policy, episodes: int, seed: int) -> list[dict]:
    """Greedy episodes of ``policy`` (a CPU copy of it: the env lives on the CPU), measured."""
    policy.eval()
    on_cpu = policy if _on_cpu(policy) else copy.deepcopy(policy).to("cpu")
    # the training's random stream is left as it was: how often one validates does not change
    # what is trained (and a resumed run continues exactly)
    with torch.no_grad(), torch.random.fork_rng(devices=[]):
        eps = run_episodes(cfg, episodes, seed=seed, policy=on_cpu)
    return measure(cfg, eps)


def _on_cpu(module) -> bool:
    return all(p.device.type == "cpu" for p in module.parameters())


def validation_config(cfg: DictConfig) -> DictConfig:
    """Whom the validation evaluates: the training person, or (``train.validation=panel``)
    synthetic people of a panel that neither trains nor tests."""
    t = cfg.train
    if t.validation == "train":
        return cfg
    if int(t.validation_offset) == int(cfg.fidelity.heldout_offset):
        raise ConfigError("train.validation_offset", f"is {int(t.validation_offset)}, the "
                          "held-out test panel's offset (fidelity.heldout_offset): validation "
                          "people must not be test people")  # fmt: skip
    panel = cfg.panel.copy()
    panel.seed = int(cfg.panel.seed) + int(t.validation_offset)
    human = cfg.human
    if human.kind != "parametric":  # the panel's people, as the schema's defaults simulate them
        human = OmegaConf.structured(ParametricHumanConfig())
    return derive(cfg, human=human, panel=panel)


def validate_policy(cfg: DictConfig, policy, episodes: int) -> dict:
    """One validation evaluation: its summary, tagged with the training episodes."""
    seed = int(cfg.seed) + int(cfg.train.eval_seed_offset)
    per = evaluate_policy(validation_config(cfg), policy, int(cfg.train.eval_episodes), seed)
    policy.train()
    return {"episodes_trained": episodes, **summary(per)}


def crossed(every: int, before: int, after: int) -> bool:
    """Did a batch that took the episode count from ``before`` to ``after`` pass a multiple
    of ``every``?"""
    return every > 0 and after // every > before // every


SUMMARY_KEYS = ("cost_trial", "cost_chunk", "effort_scaled", "jerk_scaled", "effort", "jerk",
                "success", "completion_time")  # fmt: skip


def summary(per: list[dict], confidence: float = 0.95) -> dict:
    out = {"episodes": len(per)}
    for k in SUMMARY_KEYS:
        mean, half = mean_ci((e[k] for e in per), confidence)
        out[k], out[f"{k}_ci95"] = mean, half
    return out


def final_comparison(cfg: DictConfig, policy) -> dict:
    """The trained agent and ANN-only on the same held-out seeds, with a paired difference."""
    episodes, seed = (
        int(cfg.train.final_eval_episodes),
        int(cfg.seed) + int(cfg.train.eval_seed_offset),
    )
    ddqn = evaluate_policy(cfg, policy, episodes, seed)
    ann_cfg = derive(cfg, agent=AnnAgentConfig())
    ann = measure(ann_cfg, run_episodes(ann_cfg, episodes, seed=seed))
    diff = [d["cost_trial"] - a["cost_trial"] for d, a in zip(ddqn, ann, strict=True)]
    mean, half = mean_ci(diff, 0.95)
    return {"eval_seed": seed, "ddqn": summary(ddqn), "ann": summary(ann),
            "cost_difference_ddqn_minus_ann": {"mean": mean, "ci95": half}}  # fmt: skip


# --------------------------------------------------------------------------- the loop
def check_budget(cfg: DictConfig) -> None:
    """Refuse settings under which not one gradient step can happen."""
    a = cfg.agent
    if int(a.updates_per_batch) == 0:
        raise ConfigError("agent.updates_per_batch", "is 0: training would make no gradient "
                          "update; give it >= 1")  # fmt: skip
    ticks = float(cfg.task.time_limit) / float(cfg.plant.dt)
    limit = math.ceil(ticks / int(cfg.env.decision_ticks))
    most = (int(a.episodes) + int(a.envs)) * limit  # transitions, if every episode ran out of time
    need = max(int(a.warmup_frames), int(a.batch_size))
    if most < need:
        raise ConfigError("agent.warmup_frames", f"{int(a.episodes)} episodes give at most {most} "
                          f"transitions, fewer than the {need} the first update waits for "
                          "(agent.warmup_frames, agent.batch_size): lower them or raise "
                          "agent.episodes")  # fmt: skip


def require_learning_agent(cfg: DictConfig) -> None:
    if cfg.agent.kind != "ddqn":
        raise ConfigError("agent", f"train needs agent=ddqn (the only learning agent), got "
                          f"'{cfg.agent.kind}'")  # fmt: skip


def require_resolved_precision(cfg: DictConfig) -> None:
    """``agent.precision=auto`` is this machine's choice: ``prepare`` makes it bf16 or fp32
    before the agent's key, so that the key (and the checkpoint) says what ran."""
    if str(cfg.agent.precision) not in PRECISIONS:
        raise ConfigError("agent.precision", f"is '{cfg.agent.precision}': prepare(cfg) makes "
                          "auto bf16 or fp32 at the top of a command")  # fmt: skip


def run(cfg: DictConfig, run_dir: Path) -> dict:
    """Train on a prepared config (its person, estimator and scalers explicit paths)."""
    validate(cfg)
    require_learning_agent(cfg)
    require_resolved_precision(cfg)
    check_budget(cfg)
    seed_everything(int(cfg.seed))
    run_dir = Path(run_dir)
    a, t = cfg.agent, cfg.train
    log.info("person: %s; training until %d episodes have finished (the collector batch that "
             "reaches it is completed: up to one batch of at least agent.envs=%d more)",
             cfg.human.kind, int(a.episodes), int(a.envs))  # fmt: skip

    env = make_env(cfg, batch_size=int(a.envs), seed=int(cfg.seed))
    device = device_of(cfg)
    policy, explore, loss, target, optim = make_parts(cfg, env)
    buffer = make_buffer(cfg, device)
    counters, selection = Counters(), Selection(curve=[])
    validation_config(cfg)  # a bad validation panel fails now, not after the first batch
    collector = make_collector(env, explore, cfg, device)  # resets env (draws from its generator)
    if t.resume != "none":
        load_training(t.resume, cfg, policy, loss, target, optim, buffer, counters, env,
                      selection)  # fmt: skip
        print(f"comanip: resumed {t.resume} at {counters.episodes} episodes")
    else:
        seed_everything(int(cfg.seed))  # the same RNG state whether or not a resume follows
        env.rng.manual_seed(int(cfg.seed))
    logger = make_logger(cfg, run_dir, exp_name=f"train_ddqn_id{cfg.id}_seed{cfg.seed}")
    ckpt_dir = run_dir / "checkpoints"
    state = (cfg, policy, loss, target, optim, buffer, counters, env, selection)
    bar = Progress(total=int(a.episodes), initial=counters.episodes, unit="ep", desc="train ddqn",
               disable=None if t.progress else True)  # fmt: skip
    start, env_time, update_time = time.perf_counter(), 0.0, 0.0
    tick = time.perf_counter()
    explore[1].eps.fill_(epsilon(cfg, counters.episodes))

    try:
        for batch in collector:
            env_time += time.perf_counter() - tick
            counters.batches += 1
            counters.frames += batch.numel()
            if counters.batches == 1 and t.resume == "none":  # statistics of a random-policy batch
                fit_obs_norm(policy, batch["obs"])
                sync_buffers(loss)
            done = batch["next", "done"].squeeze(-1)
            finished = batch["next"][done]
            before = counters.episodes
            counters.episodes += len(finished)
            explore[1].eps.fill_(epsilon(cfg, counters.episodes))
            buffer.extend(batch.reshape(-1).select(*BUFFER_KEYS))

            tick = time.perf_counter()
            losses, qs = gradient_steps(cfg, policy, loss, optim, buffer, counters,
                                        (target, len(finished)))  # fmt: skip
            update_time += time.perf_counter() - tick

            row = progress_row(cfg, counters, float(explore[1].eps), env_time, update_time, losses,
                               qs, finished)  # fmt: skip
            log_row(logger, "train", row, step=counters.episodes)
            bar.update(counters.episodes - bar.n)
            bar.set_postfix(ret=f"{row.get('episode_return', float('nan')):.2f}",
                            eps=f"{row['epsilon']:.2f}")  # fmt: skip

            last = counters.episodes >= int(a.episodes)
            if crossed(int(t.eval_every), before, counters.episodes) and not last:
                select(cfg, policy, counters.episodes, selection, ckpt_dir, logger)
            if t.checkpoint_every and counters.batches % int(t.checkpoint_every) == 0 and not last:
                save_training(ckpt_dir / "last.pt", *state)
            if last:
                break
            tick = time.perf_counter()
    except KeyboardInterrupt as stop:  # Ctrl-C, or SIGTERM (a scheduler's pre-emption)
        collector.shutdown()
        bar.close()
        path = save_training(ckpt_dir / "last.pt", *state)
        stop.args = (f"interrupted at {counters.episodes} episodes; last checkpoint {path}; "
                     f"resume with train.resume={path}",)  # fmt: skip
        raise
    collector.shutdown()
    bar.close()
    wall = time.perf_counter() - start

    select(cfg, policy, counters.episodes, selection, ckpt_dir, logger)  # the final is a candidate
    final = save_training(ckpt_dir / "final.pt", *state)
    write_curve(run_dir / "validation.csv", selection)
    comparison = final_comparison(cfg, policy)
    log_row(logger, "eval", comparison["ddqn"], step=counters.episodes)
    close_logger(logger)
    return report(cfg, run_dir, counters, final, comparison, float(env.reward.w),
                  (wall, env_time, update_time), selection)  # fmt: skip


def select(cfg, policy, episodes: int, selection: Selection, ckpt_dir: Path, logger) -> None:
    """A validation evaluation; a new best policy replaces best.pt."""
    record = validate_policy(cfg, policy, episodes)
    log_row(logger, "eval", record, step=episodes)
    if selection.offer(record, float(cfg.train.min_success)):
        save_policy(ckpt_dir / "best.pt", cfg, policy, record)


def write_curve(path: Path, selection: Selection) -> None:
    atomic_write(path, lambda p: p.write_text(csv_text(selection.curve)))


def gradient_steps(cfg, policy, loss, optim, buffer, counters,
                   sync: tuple[HardUpdate, int]) -> tuple[list[float], list[float]]:  # fmt: skip
    """``agent.updates_per_batch`` DDQN updates once the buffer holds enough transitions;
    the losses, and the Q value of the actions taken on the last sample.

    ``sync`` is the target updater and the batch's finished episodes: their target steps are
    spread evenly over the updates, as if episodes and updates alternated (as in a sequential
    trainer), so "sync every 30 episodes" keeps its meaning however many episodes a batch has
    (all at once, a batch of 1024 episodes would sync once and not 34 times)."""
    a = cfg.agent
    target, episodes = sync
    losses, qs = [], []
    updates = int(a.updates_per_batch)
    if len(buffer) < max(int(a.warmup_frames), int(a.batch_size)):
        for _ in range(episodes):  # no update to interleave with
            target.step()
        return losses, qs
    params = list(loss.parameters())
    device = params[0].device  # where make_parts put the networks (checked there, once)
    for i in range(updates):
        sample = buffer.sample()
        with autocast(cfg, device):
            out = loss(sample)
        optim.zero_grad(set_to_none=True)
        out["loss"].float().backward()
        torch.nn.utils.clip_grad_norm_(params, float(a.grad_clip), foreach=True)
        optim.step()
        for _ in range(episodes * (i + 1) // updates - episodes * i // updates):
            target.step()
        counters.updates += 1
        losses.append(out["loss"].detach())
    with torch.no_grad():
        qs.append(float(policy(sample.select("obs"))["chosen_action_value"].mean()))
    return [float(x) for x in torch.stack(losses).float().cpu()], qs


def progress_row(cfg, counters, eps: float, env_time: float, update_time: float, losses, qs,
                 finished) -> dict:  # fmt: skip
    """One line of the training log: progress, rates, losses and the finished episodes."""
    ticks = counters.frames * int(cfg.env.decision_ticks)
    row = {"episodes": counters.episodes, "epsilon": eps,
           "ticks_per_second": ticks / max(env_time, 1e-9),
           "updates_per_second": counters.updates / max(update_time, 1e-9)}  # fmt: skip
    if losses:
        row.update(loss=float(np.mean(losses)), q_value=float(np.mean(qs)))
    if len(finished):
        row.update(
            episode_return=float(finished["episode_return"].mean()),
            cost_chunk=float(finished["episode_cost"].mean()),
            effort=float(finished["episode_effort_scaled"].mean()),
            jerk=float(finished["episode_jerk_scaled"].mean()),
            success=float(finished["success"].float().mean()),
        )
    return row


def report(cfg, run_dir: Path, counters, final: Path, comparison: dict, w: float,
           times: tuple[float, float, float], selection: Selection) -> dict:  # fmt: skip
    """train_metrics.json and the closing lines."""
    wall, env_time, update_time = times
    result = {
        "episodes": counters.episodes, "frames": counters.frames, "updates": counters.updates,
        "batches": counters.batches, "wall_time_s": wall, "env_time_s": env_time,
        "update_time_s": update_time,
        "ticks_per_second": counters.frames * int(cfg.env.decision_ticks) / max(env_time, 1e-9),
        "updates_per_second": counters.updates / max(update_time, 1e-9),
        "checkpoint": str(final), "w": w, "final_eval": comparison,
        "best_checkpoint": str(final.with_name("best.pt")),
        "selection": {"rule": f"lowest cost_trial with success >= {float(cfg.train.min_success)}"
                      f" on the {cfg.train.validation} validation people",
                      "best": selection.best, "curve": selection.curve},
    }  # fmt: skip
    result["episodes_budget"] = int(cfg.agent.episodes)
    write_json(run_dir / "train_metrics.json", result)
    d, n = comparison["ddqn"], comparison["ann"]
    diff = comparison["cost_difference_ddqn_minus_ann"]
    over = counters.episodes - int(cfg.agent.episodes)
    if over > 0:
        print(f"trained {counters.episodes} episodes for a budget of {int(cfg.agent.episodes)}: "
              f"the last collector batch finished its {over} extra")  # fmt: skip
    if counters.updates == 0:
        log.warning("no gradient update happened (the buffer never reached agent.warmup_frames"
                    "=%d): the agent is its initial network", int(cfg.agent.warmup_frames))
    print(
        f"trained {counters.episodes} episodes in {wall:.0f} s ({counters.updates} updates); "
        f"final policy, held-out cost_trial: ddqn {d['cost_trial']:.4f} ± "
        f"{d['cost_trial_ci95']:.4f} (parks {d['success']:.0%}), ann {n['cost_trial']:.4f} ± "
        f"{n['cost_trial_ci95']:.4f} (parks {n['success']:.0%}), paired difference "
        f"{diff['mean']:+.4f} ± {diff['ci95']:.4f}"
    )
    b = selection.best
    print(f"best.pt: the policy after {b['episodes_trained']} episodes (validation cost_trial "
          f"{b['cost_trial']:.4f}, parks {b['success']:.0%}; {len(selection.curve)} evaluations)")
    print(f"checkpoints: {final.with_name('best.pt')} (selected), {final} (final)")
    return result
