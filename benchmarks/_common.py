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


def untrained_person(path, cfg) -> None:
    """A C-VAE checkpoint of ``cfg``'s person shape with untrained weights (what the tick
    costs does not depend on them), a vector per subject of a six-subject panel."""
    from comanip.artifacts.checkpoints import save_checkpoint
    from comanip.humans.cvae import build, fit_settings

    settings = fit_settings(cfg)
    save_checkpoint(path, "human", build(settings, n_subjects=6).state_dict(),
                    {"config": settings, "subjects": list(range(6))})  # fmt: skip
