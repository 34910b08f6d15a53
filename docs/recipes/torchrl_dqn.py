"""A Double DQN on comanip's env, written as TorchRL's sota DQN example is, against the public
API only (``comanip.compose``, ``comanip.prepare``, ``comanip.make_env``).

    python docs/recipes/torchrl_dqn.py                   # a few minutes
    python docs/recipes/torchrl_dqn.py --frames 2000     # a smoke run

The env is a single env (``batch_size=[]``); one step is one agent decision (40 control ticks),
the action one of five multipliers of the intent index K_HII, the reward minus the chunk's
weighted effort and jerk. comanip's own trainer (``python -m comanip.train agent=ddqn``) does
the same with many episodes in parallel and the thesis' schedule of exploration and target
syncs; this script is what a TorchRL user would write first.
"""

from __future__ import annotations

import argparse

import torch
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import ObservationNorm, TransformedEnv
from torchrl.modules import MLP, EGreedyModule, QValueActor
from torchrl.objectives import DQNLoss, HardUpdate

import comanip


def make_env(overrides: list[str], norm_steps: int = 200) -> TransformedEnv:
    cfg = comanip.prepare(comanip.compose(["agent=ann", *overrides]))  # builds what is missing
    env = TransformedEnv(comanip.make_env(cfg, seed=cfg.seed),
                         ObservationNorm(in_keys=["obs"], standard_normal=True))
    env.transform.init_stats(num_iter=norm_steps, reduce_dim=0, cat_dim=0)
    return env


def make_policy(env: TransformedEnv) -> QValueActor:
    n_obs = env.observation_spec["obs"].shape[-1]
    mlp = MLP(in_features=n_obs, out_features=env.action_spec.space.n, num_cells=[128, 128])
    return QValueActor(mlp, in_keys=["obs"], spec=env.action_spec)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=30_000, help="agent decisions in all")
    parser.add_argument("--batch", type=int, default=500, help="decisions per collector batch")
    parser.add_argument("--norm-steps", type=int, default=200,
                        help="random decisions that fit the observation normalizer")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. id=4 human=cvae")
    args = parser.parse_args(argv)
    torch.manual_seed(0)

    env = make_env(args.overrides, args.norm_steps)
    policy = make_policy(env)
    greedy = EGreedyModule(env.action_spec, eps_init=1.0, eps_end=0.05,
                           annealing_num_steps=args.frames // 2)
    explore = TensorDictSequential(policy, greedy)
    collector = Collector(env, explore, frames_per_batch=args.batch, total_frames=args.frames)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(50_000), batch_size=256)
    loss = DQNLoss(policy, action_space=env.action_spec, double_dqn=True, delay_value=True)
    loss.make_value_estimator(gamma=0.9)
    target = HardUpdate(loss, value_network_update_interval=50)
    optim = torch.optim.Adam(loss.parameters(), lr=1e-3)

    returns, decisions = [], 0
    for data in collector:
        decisions += data.numel()
        buffer.extend(data.reshape(-1))
        explore[1].step(data.numel())
        for _ in range(16):
            sample = buffer.sample()
            value = loss(sample)["loss"]
            optim.zero_grad()
            value.backward()
            optim.step()
            target.step()
        done = data["next", "done"].squeeze(-1)
        if done.any():
            returns.append(float(data["next", "episode_return"][done].mean()))
            print(f"{decisions} decisions, mean return of finished episodes {returns[-1]:.3f}")
    collector.shutdown()
    return {"returns": returns, "decisions": decisions}


if __name__ == "__main__":
    main()
