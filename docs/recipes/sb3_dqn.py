"""Stable-Baselines3's DQN on comanip through Gymnasium, against the public API only.

    python docs/recipes/sb3_dqn.py                    # a few minutes
    python docs/recipes/sb3_dqn.py --steps 500        # a smoke run

``gymnasium.make("comanip/CoManip-v0")`` is one episode at a time: a step is one decision (40
control ticks), the action one of five multipliers of the intent index K_HII on the adaptive
(ANN-only) schedule, the reward minus the chunk's weighted effort and jerk.
"""

from __future__ import annotations

import argparse

import gymnasium
from stable_baselines3 import DQN
from stable_baselines3.common.logger import Logger

import comanip.gym  # noqa: F401  (registers comanip/CoManip-v0)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="agent decisions")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. id=4 human=cvae")
    args = parser.parse_args(argv)

    env = gymnasium.make("comanip/CoManip-v0", overrides=args.overrides)
    model = DQN("MlpPolicy", env, learning_starts=min(1000, args.steps // 2), seed=0, verbose=0)
    model.set_logger(Logger(folder=None, output_formats=[]))  # else an empty /tmp/SB3-* a run
    model.learn(total_timesteps=args.steps)

    obs, _ = env.reset(seed=1)
    total, done = 0.0, False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, info = env.step(int(action))
        total += float(reward)
        done = terminated or truncated
    print(f"greedy episode after {args.steps} decisions: return {total:.3f}, parked {terminated}")
    return {"return": total, "parked": bool(terminated)}


if __name__ == "__main__":
    main()
