"""Where a training batch's time goes: the person, the estimator, the plant, the shield, the
task, the rest of the env's tick, TorchRL's collector, the replay buffer, and the update's
forward, backward and optimizer step.

    python benchmarks/profile_train.py [--batches 3] [overrides ...]   e.g. human=parametric

The batches are the trainer's own (``agent=ddqn``, the thesis' sizes by default: 128 episodes
at once, 256 updates of 512 per batch), built by its factories. Each part is timed by wrapping
the method that does it (``time.perf_counter`` around every call), so the parts add up to the
whole: ``collector overhead`` is the collector's time minus the env's steps, ``tick (rest)``
the env's steps minus the parts of the tick. Prerequisites are resolved first and not timed.
"""

from __future__ import annotations

import argparse
import logging
import time
from collections import defaultdict
from contextlib import contextmanager

import torch

import comanip
from comanip.stages.train import (
    autocast,
    fit_obs_norm,
    make_buffer,
    make_collector,
    make_parts,
    sync_buffers,
)

SPENT: dict[str, float] = defaultdict(float)


def timed(obj, name: str, label: str) -> None:
    """Replace ``obj.name`` by a version that adds its wall time to ``SPENT[label]``."""
    inner = getattr(obj, name)

    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        try:
            return inner(*args, **kwargs)
        finally:
            SPENT[label] += time.perf_counter() - start

    setattr(obj, name, wrapper)


@contextmanager
def clock(label: str):
    start = time.perf_counter()
    yield
    SPENT[label] += time.perf_counter() - start


def instrument(env) -> None:
    timed(env.human, "forward", "person")
    timed(env.intent, "forward", "intent estimator")
    timed(env.schedule, "forward", "gain schedule")
    for name in ("admittance", "halt", "step_robot", "robot_force"):
        timed(env.plant, name, "plant")
    timed(env.shield, "admit", "shield")
    timed(env.shield, "command", "shield")
    env.shield = _Called(env.shield, "shield")  # called once per tick for the gain
    env.faults = _Called(env.faults, "faults")
    timed(env.task, "update", "task")
    timed(env, "_step", "env step")


class _Called:
    """A callable component whose ``__call__`` is timed, other attributes passed through."""

    def __init__(self, inner, label: str):
        self._inner, self._label = inner, label

    def __call__(self, *args, **kwargs):
        with clock(self._label):
            return self._inner(*args, **kwargs)

    def __getattr__(self, name):
        return getattr(self._inner, name)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", type=int, default=3, help="collector batches to time")
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    cfg = comanip.prepare(comanip.compose(["agent=ddqn", "id=6", "logger=none",
                                           *args.overrides]))  # fmt: skip
    a = cfg.agent
    env = comanip.make_env(cfg, batch_size=int(a.envs), seed=int(cfg.seed))
    policy, explore, loss, target, optim = make_parts(cfg, env)
    buffer = make_buffer(cfg)
    instrument(env)
    collector = make_collector(env, explore, cfg)
    timed(buffer, "extend", "replay buffer")
    timed(buffer, "sample", "replay buffer")
    batches, frames, updates = 0, 0, 0
    start = time.perf_counter()
    tick = time.perf_counter()
    for batch in collector:
        SPENT["collector (all)"] += time.perf_counter() - tick
        if batches == 0:
            fit_obs_norm(policy, batch["obs"])
            sync_buffers(loss)
        buffer.extend(batch.reshape(-1).select("obs", "action", ("next", "obs"),
                                               ("next", "reward"), ("next", "done"),
                                               ("next", "terminated")))  # fmt: skip
        frames += batch.numel()
        for _ in range(int(a.updates_per_batch)):
            sample = buffer.sample()
            with clock("update: forward (loss)"), autocast(cfg, torch.device("cpu")):
                out = loss(sample)
            optim.zero_grad(set_to_none=True)
            with clock("update: backward"):
                out["loss"].backward()
            with clock("update: optimizer"):
                torch.nn.utils.clip_grad_norm_(list(loss.parameters()), float(a.grad_clip),
                                               foreach=True)  # fmt: skip
                optim.step()
            updates += 1
        batches += 1
        if batches >= args.batches:
            break
        tick = time.perf_counter()
    collector.shutdown()
    total = time.perf_counter() - start
    report(total, batches, frames, updates, int(cfg.env.decision_ticks))


def report(total: float, batches: int, frames: int, updates: int, ticks: int) -> None:
    parts = ("person", "intent estimator", "gain schedule", "plant", "shield", "faults", "task")
    tick_parts = sum(SPENT[p] for p in parts)
    rows = [(p, SPENT[p]) for p in parts]
    rows.append(("tick (rest: recording, metrics, bookkeeping)", SPENT["env step"] - tick_parts))
    rows.append(("collector overhead (TorchRL)", SPENT["collector (all)"] - SPENT["env step"]))
    rows.append(("replay buffer (extend, sample)", SPENT["replay buffer"]))
    for key in ("update: forward (loss)", "update: backward", "update: optimizer"):
        rows.append((key, SPENT[key]))
    rows.append(("other", total - sum(t for _, t in rows)))
    print(f"\n{batches} collector batches, {frames} decisions ({frames * ticks} ticks), "
          f"{updates} updates, {total:.1f} s\n")  # fmt: skip
    print("| part | s | % |\n|---|---:|---:|")
    for name, seconds in rows:
        print(f"| {name} | {seconds:.2f} | {100 * seconds / total:.1f} |")


if __name__ == "__main__":
    main()
