"""Decisions per second: Stable-Baselines3's DQN on the Gymnasium adapter vs ``comanip.train``,
the same number of agent decisions, the same update budget per decision, one run.

    python benchmarks/peer_sb3.py [--decisions 4700] [overrides ...]    e.g. id=4

The way a user without comanip's trainer would do it: ``gymnasium.make("comanip/CoManip-v0")``
(one episode at a time, the C-VAE person and the ANN estimator in the loop) and SB3's DQN with
the thesis' network and settings (Table 3.2: hidden 200-500-200-100, batch 512, memory 50000,
lr 0.01, gamma 0.9), one gradient step per ``round(1 / u)`` decisions where ``u`` is comanip's
updates per decision. comanip trains one collector batch of ``agent.envs`` episodes that holds
the same number of decisions (``agent.envs x`` the longest episode), with the same ``u``.
Prerequisites are resolved through the cache first and not timed.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import gymnasium

import comanip
import comanip.gym  # noqa: F401  (registers comanip/CoManip-v0)
from comanip.stages.train import run as train

SETTINGS = ["agent=ddqn", "human=cvae", "id=6", "logger=none", "train.eval_every=0",
            "train.checkpoint_every=0", "train.final_eval_episodes=8",
            "train.progress=false"]  # fmt: skip


def comanip_rate(cfg, decisions: int) -> tuple[int, float, float]:
    """(decisions, seconds, updates per decision) of one collector batch of about ``decisions``."""
    ticks = float(cfg.task.time_limit) / float(cfg.plant.dt)
    steps = math.ceil(ticks / int(cfg.env.decision_ticks))  # the longest episode, in decisions
    envs = max(1, round(decisions / steps))
    per_decision = int(cfg.agent.updates_per_batch) / (int(cfg.agent.envs) * steps)
    run_cfg = cfg.copy()
    run_cfg.agent.envs, run_cfg.agent.episodes, run_cfg.agent.warmup_frames = envs, 1, 0
    run_cfg.agent.updates_per_batch = max(1, round(per_decision * envs * steps))
    with tempfile.TemporaryDirectory() as tmp:
        result = train(run_cfg, Path(tmp))
    return result["frames"], result["env_time_s"] + result["update_time_s"], per_decision


def sb3_rate(overrides: list[str], decisions: int, per_decision: float) -> float:
    from stable_baselines3 import DQN

    env = gymnasium.make("comanip/CoManip-v0", overrides=overrides)
    every = max(1, round(1 / per_decision))
    model = DQN("MlpPolicy", env, policy_kwargs={"net_arch": [200, 500, 200, 100]},
                batch_size=512, buffer_size=50_000, learning_rate=0.01, gamma=0.9,
                learning_starts=512, train_freq=every, gradient_steps=1, seed=0,
                verbose=0, device="cpu")  # fmt: skip
    start = time.perf_counter()
    model.learn(total_timesteps=decisions)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--decisions", type=int, default=4700)
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    cfg = comanip.prepare(comanip.compose([*SETTINGS, *args.overrides]))
    # the adapter's person, estimator and scalers: the same artifacts, by path
    paths = ["human=cvae", f"human.checkpoint={cfg.human.checkpoint}",
             f"intent.checkpoint={cfg.intent.checkpoint}", f"reward.scalers={cfg.reward.scalers}",
             f"id={cfg.id}"]  # fmt: skip
    ours, ours_s, per_decision = comanip_rate(cfg, args.decisions)
    sb3_s = sb3_rate(paths, ours, per_decision)
    rows = [("SB3 DQN on the Gymnasium adapter (batch 1)", ours, sb3_s),
            (f"comanip.train (one batch of {ours} decisions)", ours, ours_s)]  # fmt: skip
    print(f"\nupdates per decision {per_decision:.4f} (SB3: one every {round(1 / per_decision)})")
    print("| trainer | decisions | s | decisions/s |\n|---|---:|---:|---:|")
    for name, n, s in rows:
        print(f"| {name} | {n} | {s:.1f} | {n / s:,.0f} |")
    print(f"\nratio: {sb3_s / ours_s:,.0f}x the decisions per second")


if __name__ == "__main__":
    main()
