"""Latency of one control tick of the intent estimator + gain schedule at batch 1, and env
throughput at N = 1024 with ``intent=ann`` next to ``intent=none``.

    python benchmarks/intent_latency.py [--ticks 20000]

Weights do not change the cost, so the network is a freshly initialized one of the Table 3.1
shape (saved as a temporary checkpoint for the env). Eager torch, 1 thread for the latency
(as a control loop would pin it), the default threads for throughput.
"""

from __future__ import annotations

import argparse
import gc
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from _common import env_rate
from tensordict import TensorDict

import comanip
from comanip.artifacts.checkpoints import save_checkpoint
from comanip.intent.estimator import IntentEstimator, IntentNet, fit_settings
from comanip.sim.schedule import make_schedule


def tick_latency(cfg, ticks: int) -> np.ndarray:
    torch.set_num_threads(1)
    est = IntentEstimator(IntentNet(40, [50] * 5, 0.01))
    sched = make_schedule(cfg)
    td = TensorDict(
        {"intent_window": torch.randn(1, 40, 2), "multiplier": torch.ones(1),
         "G_fixed": torch.full((1,), float("nan")), "I": torch.zeros(1)},
        batch_size=[1],
    )  # fmt: skip
    out = np.empty(ticks)
    gc.disable()
    try:
        with torch.no_grad():
            for k in range(ticks + 500):
                td["intent_window"] = torch.roll(td["intent_window"], -1, 1)
                start = time.perf_counter_ns()
                sched(est(td))
                elapsed = time.perf_counter_ns() - start
                if k >= 500:  # warm-up
                    out[k - 500] = elapsed / 1000.0
    finally:
        gc.enable()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=20000)
    parser.add_argument("--steps", type=int, default=10)
    args = parser.parse_args()
    base = comanip.compose(["agent=ann"])
    threads = torch.get_num_threads()
    lat = tick_latency(base, args.ticks)
    torch.set_num_threads(threads)
    with tempfile.TemporaryDirectory() as tmp:
        ckpt = Path(tmp) / "intent.pt"
        net = IntentNet(40, [50] * 5, 0.01)
        save_checkpoint(ckpt, "intent", net.state_dict(), {"config": fit_settings(base)})
        ann = comanip.compose(["agent=ann", f"intent.checkpoint={ckpt}"])
        none = comanip.compose(["agent=ann", "intent=none"])
        rate_none = env_rate(none, 1024, args.steps)
        rate_ann = env_rate(ann, 1024, args.steps)
    p = np.percentile(lat, [50, 99, 99.9])
    print(f"torch {torch.__version__}; latency with 1 thread, gc off; env with {threads} threads")
    print("| estimator + schedule, batch 1 | median (us) | p99 (us) | p99.9 (us) | max (us) |")
    print("|---|---:|---:|---:|---:|")
    print(f"| {args.ticks} ticks | {p[0]:.0f} | {p[1]:.0f} | {p[2]:.0f} | {lat.max():.0f} |")
    print()
    print("| env at N = 1024 | ticks/s |")
    print("|---|---:|")
    print(f"| intent=none | {rate_none:,.0f} |")
    print(f"| intent=ann | {rate_ann:,.0f} |")


if __name__ == "__main__":
    main()
