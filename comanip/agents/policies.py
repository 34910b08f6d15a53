"""Agents: the controllers that pick the multiplier of K_HII every decision.

Fixed-gain and ANN-only controllers have no trainable parameters; they always choose the
multiplier 1, so they run through the same env, trainer and evaluator as a learned agent. A
fixed-gain policy also pins G_H: it gives each episode the env's reset input ``G_fixed``
(:func:`reset_inputs`), which the gain schedule then holds. Each agent's schema (below)
builds its policy; :func:`make_policy` asks the composed one.

The DDQN agent (thesis layer two) is a TorchRL ``QValueActor`` over an MLP, behind an
``ObservationNorm`` whose statistics are fitted on the first collected batch and saved with the
weights: ``policy = ObservationNorm(obs -> obs_norm) >> QValueActor(obs_norm -> action)``.
The intent estimator and the gain schedule run every tick inside the env (125 Hz, between the
agent's decisions); they are frozen and read no agent weights.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.data import Categorical
from torchrl.envs.transforms import ObservationNorm
from torchrl.modules import MLP, QValueActor

from comanip.artifacts.checkpoints import CheckpointError, check_matches, load_checkpoint, resolved
from comanip.config import CONDITIONS, NOT_IN_KEY, component, require, require_positive, schema
from comanip.sim.observation import obs_size

log = logging.getLogger(__name__)


class ConstantPolicy(TensorDictModuleBase):
    """Always the same action index."""

    in_keys = ["obs"]
    out_keys = ["action"]

    def __init__(self, index: int):
        super().__init__()
        self.index = index

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        td["action"] = torch.full(td.batch_size, self.index, dtype=torch.long)
        return td


class RandomPolicy(TensorDictModuleBase):
    """A uniformly random multiplier index at every decision, from its own seeded generator:
    the adaptive gains a learning agent might try (the learned person's fidelity under them)."""

    in_keys = ["obs"]
    out_keys = ["action"]

    def __init__(self, n_actions: int, seed: int):
        super().__init__()
        self.n_actions = n_actions
        self.gen = torch.Generator().manual_seed(int(seed))

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        td["action"] = torch.randint(self.n_actions, td.batch_size, generator=self.gen)
        return td


def controller_name(cfg: DictConfig) -> str:
    """The name rows and figures use: fixed_min | fixed_nom | fixed_max | ann | ddqn."""
    if cfg.agent.kind == "fixed":
        return f"fixed_{cfg.agent.gain}"
    return str(cfg.agent.kind)


class FixedGainPolicy(ConstantPolicy):
    """G_H pinned at ``G`` for whole episodes: multiplier 1, and ``G_fixed`` at every reset
    (:func:`reset_inputs`; the evaluator passes it, so an episode starts at ``G``) and with
    every action (so a plain ``env.rollout(n, policy)`` pins it from its first decision)."""

    out_keys = ["action", "G_fixed"]

    def __init__(self, index: int, G: float):
        super().__init__(index)
        self.G = G

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        td = super().forward(td)
        td["G_fixed"] = torch.full(td.batch_size, self.G)
        return td

    def reset_inputs(self, n: int) -> dict[str, torch.Tensor]:
        return {"G_fixed": torch.full((n,), self.G)}


def reset_inputs(policy, n: int) -> dict[str, torch.Tensor]:
    """What ``policy`` sets at the start of each of ``n`` episodes (the env's reset inputs)."""
    inputs = getattr(policy, "reset_inputs", None)
    return inputs(n) if callable(inputs) else {}


def unit_index(cfg: DictConfig) -> int:
    """The action whose multiplier is 1 (no change to K_HII)."""
    return list(cfg.env.multipliers).index(1.0)


def make_policy(cfg: DictConfig) -> TensorDictModuleBase:
    """The greedy policy of the configured agent, built by its schema."""
    return component(cfg, "agent").build(cfg)


# --------------------------------------------------------------------------- DDQN
PRECISIONS = ("fp32", "bf16")  # of the DDQN update's forward and backward
AUTO_PRECISION = "auto"  # bf16 where the device has it natively, else fp32 (``resolve_precision``)
SELECT = ("best", "final")  # the checkpoint of a cached training that agent.checkpoint=auto uses
POLICY_KEYS = ("hidden",)  # the agent settings that decide the network's shape


def native_bf16(device: torch.device) -> bool:
    """Whether ``device`` runs bf16 matmuls natively: a CUDA device that supports bf16, a CPU
    whose oneDNN has bf16 kernels (AVX-512 BF16 or AMX). Elsewhere (AVX2) torch emulates bf16,
    and the update under autocast is many times slower than in fp32 (docs/performance.md)."""
    if device.type == "cuda":
        return bool(torch.cuda.is_available() and torch.cuda.is_bf16_supported())
    return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())


def resolve_precision(agent: DictConfig) -> str:
    """``agent.precision``, with ``auto`` made bf16 or fp32 for ``agent.device`` (the value the
    agent's key and its training see: an agent trained in fp32 is another agent)."""
    if str(agent.precision) != AUTO_PRECISION:
        return str(agent.precision)
    return "bf16" if native_bf16(torch.device(str(agent.device))) else "fp32"


def make_ddqn_policy(cfg: DictConfig) -> TensorDictSequential:
    """ObservationNorm (identity until fitted) then a QValueActor over the Table 3.2 MLP."""
    n_obs, n_actions = obs_size(cfg), len(cfg.env.multipliers)
    norm = ObservationNorm(loc=torch.zeros(n_obs), scale=torch.ones(n_obs), in_keys=["obs"],
                           out_keys=["obs_norm"], standard_normal=True)  # fmt: skip
    mlp = MLP(in_features=n_obs, out_features=n_actions, num_cells=list(cfg.agent.hidden),
              activation_class=torch.nn.ReLU)  # fmt: skip
    actor = QValueActor(mlp, in_keys=["obs_norm"], spec=Categorical(n_actions))
    return TensorDictSequential(norm, actor)


def fit_obs_norm(policy: TensorDictSequential, obs: torch.Tensor) -> None:
    """Standardize observations with the statistics of a batch (kept in the state dict)."""
    norm = policy[0]
    flat = obs.reshape(-1, obs.shape[-1])
    norm.loc.copy_(flat.mean(0))
    norm.scale.copy_(flat.std(0).clamp_min(1e-3))


def policy_manifest(cfg: DictConfig) -> dict:
    return {
        "config": {"hidden": list(cfg.agent.hidden), "obs": obs_size(cfg),
                   "actions": len(cfg.env.multipliers),
                   "multipliers": [float(m) for m in cfg.env.multipliers]},
        "agent": OmegaConf.to_container(cfg.agent, resolve=True),
    }  # fmt: skip


def trained_for(manifest: dict) -> dict[str, object]:
    """The ID and person a checkpoint's agent was trained with (empty if it does not say)."""
    text = manifest.get("config_yaml")
    if not text:
        return {}
    trained = OmegaConf.create(text)
    return {"id": trained.get("id"), "human": OmegaConf.select(trained, "human.kind")}


def warn_if_elsewhere(manifest: dict, cfg: DictConfig, path: str | Path) -> None:
    """An agent used at another ID or with another person than it was trained for: allowed
    (transfer is a question worth asking), but said, with both values."""
    was = trained_for(manifest)
    now = {"id": int(cfg.id), "human": str(cfg.human.kind)}
    moved = [f"{k}={was[k]} -> {k}={now[k]}" for k in ("id", "human")
             if was.get(k) is not None and str(was[k]) != str(now[k])]  # fmt: skip
    if moved:
        log.warning("agent.checkpoint %s was trained at %s; used here at %s (%s)", path,
                    ", ".join(f"{k}={was[k]}" for k in ("id", "human")),
                    ", ".join(f"{k}={now[k]}" for k in ("id", "human")), "; ".join(moved))


def load_ddqn_policy(path: str | Path, cfg: DictConfig) -> TensorDictSequential:
    """A trained agent's greedy policy from a training checkpoint (or its policy part)."""
    state, manifest = load_checkpoint(path, "agent")
    check_matches("agent", manifest, policy_manifest(cfg)["config"])
    warn_if_elsewhere(manifest, cfg, path)
    policy = make_ddqn_policy(cfg)
    weights = {k[len("policy/") :]: v for k, v in state.items() if k.startswith("policy/")}
    try:
        policy.load_state_dict(weights)
    except RuntimeError as err:
        raise CheckpointError(f"agent checkpoint {path} does not fit agent=ddqn: {err}") from None
    return policy.eval()


# --------------------------------------------------------------------------- the cache


# --------------------------------------------------------------------------- schemas
class AgentSchema:
    """What every agent schema answers besides ``build(cfg)``."""

    def pinned_gain(self, cfg: DictConfig) -> float | None:
        """G_H held for whole episodes (fixed-gain controllers); None: adaptive."""
        return None


@schema("agent", "fixed")
@dataclass
class FixedAgentConfig(AgentSchema):
    """A fixed admittance scaling: G_H pinned at G_min, G_nom or G_max."""

    kind: str = "fixed"
    gain: str = "nom"  # min | nom | max
    checkpoint: str = "none"

    def validate(self) -> None:
        require(self.kind == "fixed", "kind", "must be 'fixed' for this schema")
        require(self.gain in CONDITIONS, "gain", f"min|nom|max, got '{self.gain}'")

    def pinned_gain(self, cfg: DictConfig) -> float:
        return float(cfg.plant[f"G_{self.gain}"])

    def build(self, cfg: DictConfig) -> FixedGainPolicy:
        return FixedGainPolicy(unit_index(cfg), self.pinned_gain(cfg))


@schema("agent", "ann")
@dataclass
class AnnAgentConfig(AgentSchema):
    """ANN-only: the intent-driven schedule with the multiplier always 1 (no learning)."""

    kind: str = "ann"
    checkpoint: str = "none"

    def validate(self) -> None:
        require(self.kind == "ann", "kind", "must be 'ann' for this schema")

    def build(self, cfg: DictConfig) -> ConstantPolicy:
        return ConstantPolicy(unit_index(cfg))


@schema("agent", "ddqn")
@dataclass
class DDQNAgentConfig(AgentSchema):
    """ANN + DDQN (thesis Table 3.2): a Double DQN picks K_HII's multiplier every decision.

    Thesis values are per episode of a sequential trainer; with ``envs`` episodes simulated at
    once the translation is: epsilon decays once per finished episode (eps_init decay^k, floor
    eps_end), and the target network syncs after every ``target_sync_episodes`` finished
    episodes (TorchRL's HardUpdate, stepped once per finished episode).
    """

    kind: str = "ddqn"
    # a trained agent (a training run's checkpoints/best.pt or final.pt) for evaluate; auto:
    # the cache's agent for this setup (trained on demand), its checkpoint chosen by select
    checkpoint: str = field(default="none", metadata=NOT_IN_KEY)
    # which policy of a cached training: best (best.pt, picked on the validation people: the
    # lowest cost_trial among evaluations that park, see train.min_success) or final
    select: str = field(default="best", metadata=NOT_IN_KEY)
    episodes: int = 21000
    batch_size: int = 512
    memory: int = 50000  # replay buffer, transitions
    lr: float = 0.01
    gamma: float = 0.9
    target_sync_episodes: int = 30
    eps_init: float = 1.0
    eps_decay: float = 0.92  # per finished episode
    eps_end: float = 0.1
    hidden: list[int] = field(default_factory=lambda: [200, 500, 200, 100])
    # how the batched collector realizes it (not in the thesis)
    envs: int = 128  # episodes simulated at once (experiment=fast_training: 1024)
    steps_per_batch: int = 0  # decisions per slot per collector batch; 0: the longest episode
    updates_per_batch: int = 256  # gradient steps after each collector batch
    warmup_frames: int = 2048  # transitions in the buffer before the first update
    grad_clip: float = 10.0  # max gradient norm
    # the Q-network's forward and backward in the update: fp32, bf16 autocast (fp32 master
    # weights, loss and optimizer), or auto: bf16 where the device has it natively (AMX or
    # AVX-512 BF16 on a CPU), else fp32 (experiment=fast_training; resolved at the top, so the
    # key holds what ran: on AVX2 emulated bf16 is several times slower than fp32)
    precision: str = "fp32"
    device: str = "cpu"  # the networks' and updates' device ("cuda" where one exists)

    def validate(self) -> None:
        require(self.kind == "ddqn", "kind", "must be 'ddqn' for this schema")
        require_positive(self, "episodes", "batch_size", "memory", "lr", "target_sync_episodes",
                         "envs", "grad_clip")  # fmt: skip
        require(self.steps_per_batch >= 0, "steps_per_batch", "must be >= 0 (0: automatic)")
        require(0.0 <= self.gamma < 1.0, "gamma", f"must be in [0, 1), got {self.gamma}")
        require(0.0 < self.eps_decay <= 1.0, "eps_decay", "must be in (0, 1]")
        require(0.0 <= self.eps_end <= self.eps_init <= 1.0, "eps_end",
                "needs 0 <= eps_end <= eps_init <= 1")  # fmt: skip
        require(len(self.hidden) >= 1 and min(self.hidden) >= 1, "hidden", "layer sizes >= 1")
        require(self.updates_per_batch >= 0, "updates_per_batch", "must be >= 0")
        require(self.warmup_frames >= 0, "warmup_frames", "must be >= 0")
        require(self.precision in (*PRECISIONS, AUTO_PRECISION), "precision",
                f"one of {', '.join((*PRECISIONS, AUTO_PRECISION))}, got '{self.precision}'")
        require(self.device == "cpu" or self.device.startswith("cuda"), "device",
                f"'cpu' or 'cuda[:k]', got '{self.device}'")  # fmt: skip
        require(self.batch_size <= self.memory, "batch_size", "must be <= memory")
        require(self.select in SELECT, "select", f"one of {', '.join(SELECT)}, got "
                f"'{self.select}'")  # fmt: skip

    def build(self, cfg: DictConfig) -> TensorDictSequential:
        """The trained agent's greedy policy from ``agent.checkpoint`` (resolved at the top)."""
        if self.checkpoint in ("none", ""):
            raise CheckpointError(
                "agent=ddqn needs a trained agent to evaluate: agent.checkpoint=PATH "
                "(a run's checkpoints/best.pt from python -m comanip.train agent=ddqn), or "
                "agent.checkpoint=auto to train one into the cache"
            )
        return load_ddqn_policy(resolved(self.checkpoint, "agent.checkpoint"), cfg)
