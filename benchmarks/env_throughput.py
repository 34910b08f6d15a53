"""Env ticks per second with the parametric person, batched vs one episode at a time.

    python benchmarks/env_throughput.py [--seconds 3] [--intent none]

Both are measured in this one run (the machines are noisy): the batched env at
N = 1, 64, 1024, 4096 through TorchRL's ``env.step`` (40 ticks a step), and a plain Python
loop that runs one episode after another through the same model at N = 1. Prints a Markdown
table; the README quotes it.
"""

from __future__ import annotations

import argparse
import time

import torch

import comanip
from comanip.artifacts.checkpoints import cpu_name
from comanip.episodes.env import plain, store

NOMINAL = 2  # index of the multiplier 1.0


def batched_rate(cfg, n: int, seconds: float) -> float:
    """Ticks per second of the batched env (episodes auto-reset when they end)."""
    env = comanip.make_env(cfg, batch_size=n, prepare=True)
    td = env.reset()
    action = torch.full((n,), NOMINAL)
    ticks, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        _, td = env.step_and_maybe_reset(td.set("action", action))
        ticks += n * env.decision_ticks
    return ticks / (time.perf_counter() - start)


def loop_rate(cfg, seconds: float) -> float:
    """Ticks per second of the same model run one episode at a time, tick by tick in Python."""
    env = comanip.make_env(cfg, batch_size=1, prepare=True)
    active = torch.ones(1, dtype=torch.bool)
    ticks, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        env.reset()
        sim = plain(env.sim)  # the view the env's own step ticks on
        for _ in range(env.max_ticks):
            env._tick(sim, active)
            ticks += 1
            if bool(sim["done"][0]):
                break
        store(env.sim, sim)
    return ticks / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 4096])
    args = parser.parse_args()
    cfg = comanip.compose(["agent=fixed_nom"])
    loop = loop_rate(cfg, args.seconds)
    rows = [(n, batched_rate(cfg, n, args.seconds)) for n in args.sizes]
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {cpu_name()}")
    print("| N | ticks/s | x loop per tick |")
    print("|---:|---:|---:|")
    print(f"| loop (1 episode at a time) | {loop:,.0f} | 1.0 |")
    for n, rate in rows:
        print(f"| {n} | {rate:,.0f} | {rate / loop:,.1f} |")


if __name__ == "__main__":
    main()
