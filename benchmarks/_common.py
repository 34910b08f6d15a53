"""Shared by the benchmark scripts (run them as ``python benchmarks/<name>.py``)."""

from __future__ import annotations

import time

import torch

import comanip

NOMINAL = 2  # index of the multiplier 1.0


def env_rate(cfg, n: int, steps: int) -> float:
    """Env ticks per second at batch ``n`` over ``steps`` decisions (after one warm-up step),
    episodes resetting as they end."""
    env = comanip.make_env(cfg, batch_size=n, prepare=True)
    td = env.reset()
    action = torch.full((n,), NOMINAL)
    _, td = env.step_and_maybe_reset(td.set("action", action))
    start = time.perf_counter()
    for _ in range(steps):
        _, td = env.step_and_maybe_reset(td.set("action", action))
    return n * env.decision_ticks * steps / (time.perf_counter() - start)
