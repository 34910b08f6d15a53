"""The real-time runtime agrees with the env tick for tick; its export agrees with it."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import comanip
from comanip.agents.policies import fit_obs_norm, make_ddqn_policy, policy_manifest
from comanip.artifacts.checkpoints import save_checkpoint
from comanip.episodes.rollout import run_episodes
from comanip.robot.runtime import Controller
from comanip.sim.safety import make_shield


@pytest.fixture(scope="module")
def agent_checkpoint(tmp_path_factory):
    """A DDQN agent with random weights and fitted-looking normalizer statistics."""
    cfg = comanip.compose(["agent=ddqn", "human=parametric"])
    torch.manual_seed(3)  # the weights too, not only the statistics: the same agent in any order
    policy = make_ddqn_policy(cfg)
    fit_obs_norm(policy, torch.randn(256, 40) * torch.tensor([0.2, 20.0, 0.5, 0.5] * 10))
    path = tmp_path_factory.mktemp("agent") / "final.pt"
    state = {f"policy/{k}": v for k, v in policy.state_dict().items()}
    save_checkpoint(path, "agent", state, policy_manifest(cfg))
    return path


def _configs(intent_checkpoint, agent_checkpoint):
    base = ["human=parametric", "id=4", f"intent.checkpoint={intent_checkpoint}"]
    cfgs = {
        "ann": comanip.compose(["agent=ann", *base]),
        "ddqn": comanip.compose(["agent=ddqn", *base, f"agent.checkpoint={agent_checkpoint}"]),
        "fixed_max": comanip.compose(["agent=fixed_max", *base]),
    }
    return {name: comanip.prepare(cfg) for name, cfg in cfgs.items()}


@pytest.mark.parametrize("agent", ["ann", "ddqn", "fixed_max"])
def test_runtime_gives_the_envs_gain_sequence(intent_checkpoint, agent_checkpoint, agent):
    cfg = _configs(intent_checkpoint, agent_checkpoint)[agent]
    policy = None
    if agent == "ddqn":
        from comanip.agents.policies import make_policy

        policy = make_policy(cfg)
    eps = run_episodes(cfg, 2, seed=5, policy=policy)
    ctrl = Controller.from_checkpoints(cfg)
    for i in range(eps.count):
        F, v, G = (eps.trace(i, k).astype(np.float64) for k in ("F_h", "v", "G_H"))
        ctrl.reset()
        out = [ctrl.step(F[k], v[k - 1] if k else 0.0)[0] for k in range(len(F))]
        assert np.max(np.abs(np.array(out) - G)) < 1e-6
    if agent != "fixed_max":
        assert np.ptp(G) > 1e-3  # the gain really moved


def test_export_loads_without_pickle_and_agrees(intent_checkpoint, agent_checkpoint, tmp_path):
    cfg = _configs(intent_checkpoint, agent_checkpoint)["ddqn"]
    ctrl = Controller.from_checkpoints(cfg)
    path = ctrl.export(tmp_path / "controller.npz")
    again = Controller.from_export(path)
    rng = np.random.default_rng(0)
    ctrl.reset()
    again.reset()
    for _ in range(300):
        F, v = rng.normal(20, 10), rng.normal(0.2, 0.1)
        assert ctrl.step(F, v) == again.step(F, v)
    with np.load(path, allow_pickle=False) as data:  # plain arrays and a JSON string
        assert "__spec__" in data.files


def test_runtime_shield_matches_the_torch_shield():
    cfg = comanip.compose(["agent=fixed_nom"])
    shield = make_shield(cfg)
    state = shield.initial_state(1)
    ctrl = Controller.from_checkpoints(cfg)
    ctrl.reset()
    rng = np.random.default_rng(1)
    for _ in range(2000):
        G_des = float(rng.choice([rng.uniform(0, 4), math.nan, 2.68, 0.33]))
        F = float(rng.choice([rng.normal(0, 50), math.nan, math.inf, 900.0]))
        v = float(rng.choice([rng.normal(0, 0.5), math.nan, 1.2]))
        G_t, stop_t = shield(state, torch.tensor([G_des], dtype=torch.float64),
                             torch.tensor([F]), torch.tensor([v]))  # fmt: skip
        G_n = ctrl._shield(G_des, F, v)
        ctrl.G = G_n
        assert abs(float(G_t) - G_n) < 1e-6 and bool(stop_t) == ctrl.stop
    assert ctrl.clips == int(state["clips"]) and ctrl.faults == int(state["faults"])
