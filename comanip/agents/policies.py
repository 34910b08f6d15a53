"""Agents: the controllers that pick the multiplier of K_HII every decision.

Fixed-gain and ANN-only controllers have no trainable parameters; they always choose the
multiplier 1 (the fixed ones also pin G_H in the env, see
:func:`comanip.episodes.env.fixed_gain`), so they run through the same env, trainer and
evaluator as a learned agent.

The DDQN agent (thesis layer two) is a TorchRL ``QValueActor`` over an MLP, behind an
``ObservationNorm`` whose statistics are fitted on the first collected batch and saved with the
weights: ``policy = ObservationNorm(obs -> obs_norm) >> QValueActor(obs_norm -> action)``.
The intent estimator and the gain schedule run every tick inside the env (125 Hz, between the
agent's decisions); they are frozen and read no agent weights.
"""

from __future__ import annotations

from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.data import Categorical
from torchrl.envs.transforms import ObservationNorm
from torchrl.modules import MLP, QValueActor

from comanip.artifacts.checkpoints import CheckpointError, check_matches, load_checkpoint, resolved
from comanip.sim.observation import obs_size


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


def controller_name(cfg: DictConfig) -> str:
    """The name rows and figures use: fixed_min | fixed_nom | fixed_max | ann | ddqn."""
    if cfg.agent.kind == "fixed":
        return f"fixed_{cfg.agent.gain}"
    return str(cfg.agent.kind)


def make_policy(cfg: DictConfig) -> TensorDictModuleBase:
    """The greedy policy of the configured agent (a DDQN agent from ``agent.checkpoint``)."""
    multipliers = list(cfg.env.multipliers)
    if cfg.agent.kind in ("fixed", "ann"):
        return ConstantPolicy(multipliers.index(1.0))
    if cfg.agent.kind == "ddqn":
        if cfg.agent.checkpoint in ("none", ""):
            raise CheckpointError(
                "agent=ddqn needs a trained agent to evaluate: agent.checkpoint=PATH "
                "(a run's checkpoints/final.pt from python -m comanip.train agent=ddqn), or "
                "agent.checkpoint=auto to train one into the cache"
            )
        return load_ddqn_policy(resolved(cfg.agent.checkpoint, "agent.checkpoint"), cfg)
    raise ValueError(f"agent.kind: unknown agent '{cfg.agent.kind}'")


# --------------------------------------------------------------------------- DDQN
POLICY_KEYS = ("hidden",)  # the agent settings that decide the network's shape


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


def load_ddqn_policy(path: str | Path, cfg: DictConfig) -> TensorDictSequential:
    """A trained agent's greedy policy from a training checkpoint (or its policy part)."""
    state, manifest = load_checkpoint(path, "agent")
    check_matches("agent", manifest, policy_manifest(cfg)["config"])
    policy = make_ddqn_policy(cfg)
    weights = {k[len("policy/") :]: v for k, v in state.items() if k.startswith("policy/")}
    try:
        policy.load_state_dict(weights)
    except RuntimeError as err:
        raise CheckpointError(f"agent checkpoint {path} does not fit agent=ddqn: {err}") from None
    return policy.eval()


# --------------------------------------------------------------------------- the cache
