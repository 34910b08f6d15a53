"""Agents: what a trained agent is cached under, and which policy pins a fixed gain."""

from __future__ import annotations

import torch

import comanip
from comanip.artifacts.checkpoints import save_checkpoint
from comanip.humans.cvae import CVAE, fit_settings
from comanip.stages.resolve import training_key


def person(path, seed: int, store: str = "/data/trials"):
    torch.manual_seed(seed)
    cfg = comanip.compose(["human=cvae"])
    m = CVAE(40, [8, 16], 5, 8, 32, condition_on_id=True, condition_on_gain=True,
             condition_on_zone=True, n_subjects=6, subject_dim=2)  # fmt: skip
    save_checkpoint(path, "human", m.state_dict(), {"config": fit_settings(cfg), "store": store,
                                                    "subjects": list(range(6))})  # fmt: skip
    return path


def test_training_key_follows_the_person_and_how_it_is_simulated(tmp_path, intent_checkpoint):
    a, b = person(tmp_path / "a.pt", 0), person(tmp_path / "b.pt", 1)

    def key(*extra, human=a):
        return training_key(comanip.compose([
            "agent=ddqn", "human=cvae", f"human.checkpoint={human}",
            f"intent.checkpoint={intent_checkpoint}", "reward.scalers=none", *extra,
        ]))  # fmt: skip

    base = key()
    assert key() == base and key("eval.episodes=7", "train.progress=false") == base
    assert key("reward.time_cost=0") == base  # agents of the thesis' reward keep their key
    assert key("env.compile=false") == base  # ... and those of the eager tick
    assert key("env.compile_ticks=4") == base  # (its graph length matters only compiled)
    changed = [key(human=b), key("human.xi_0=0.5"), key("human.xi_lambda=0.1"),
               key("human.force_limit=100"), key("seed=1"), key("id=4"), key("reward.w=0.5"),
               key("agent.lr=0.001"), key("reward.time_cost=0.05"),
               key("env.compile=true"), key("env.compile=true", "env.compile_ticks=4")]  # fmt: skip
    assert base not in changed and len(set(changed)) == len(changed)
    # the same fitted person in another cache (its manifest names another store folder)
    (tmp_path / "elsewhere").mkdir()
    elsewhere = person(tmp_path / "elsewhere" / "a.pt", 0, store="/other/cache/trials")
    assert key(human=elsewhere) == base


def test_the_fixed_gain_lives_in_the_fixed_gain_policy():
    """The env never reads cfg.agent: a fixed-gain controller pins G_H through its policy's
    reset inputs, and the same env without them runs the adaptive schedule."""
    from tensordict import TensorDict

    from comanip.agents.policies import FixedGainPolicy, make_policy, reset_inputs
    from comanip.episodes.env import make_env

    cfg = comanip.prepare(comanip.compose(["agent=fixed_max", "id=4"]))
    policy = make_policy(cfg)
    assert isinstance(policy, FixedGainPolicy) and cfg.plant.G_max == policy.G
    env = make_env(cfg, batch_size=2)
    assert float(env.reset()["G_H"][0]) == cfg.plant.G_nom  # no reset input: adaptive
    pinned = env.reset(TensorDict(reset_inputs(policy, 2), batch_size=[2]))
    td = env.step(policy(pinned))["next"]
    assert torch.allclose(td["G_H"], torch.full((2,), float(cfg.plant.G_max)))
    assert reset_inputs(make_policy(comanip.compose(["agent=ann"])), 2) == {}
    # a plain TorchRL rollout: the policy's output pins G_H from its first decision on
    rolled = make_env(cfg, batch_size=2).rollout(3, policy)
    assert torch.allclose(rolled["next", "G_H"][:, -1], torch.full((2,), float(cfg.plant.G_max)))
