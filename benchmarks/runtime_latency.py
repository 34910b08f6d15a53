"""One runtime tick at batch 1 over 100k ticks: median, p99, p99.9 and max in microseconds.

    python benchmarks/runtime_latency.py [--ticks 100000]

The controller is ANN + DDQN with the default shapes (5 x 50 estimator, [200, 500, 200, 100]
Q-network) and random weights: the cost does not depend on the values. Settings are the
deploy loop's: the garbage collector off during the loop, BLAS limited to one thread (set
before NumPy loads; a 40 x 200 product gains nothing from threads and loses to their wake-up).
For comparison the same estimator + Q-network in eager torch (one thread, no_grad) per tick.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import gc  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

import comanip  # noqa: E402
from comanip.agents.policies import make_ddqn_policy, policy_manifest  # noqa: E402
from comanip.artifacts.checkpoints import save_checkpoint  # noqa: E402
from comanip.intent.estimator import IntentNet  # noqa: E402
from comanip.intent.estimator import fit_settings as intent_settings  # noqa: E402
from comanip.robot.runtime import Controller  # noqa: E402


def percentiles(ns: np.ndarray) -> dict[str, float]:
    us = ns / 1e3
    return {"median": float(np.median(us)), "p99": float(np.percentile(us, 99)),
            "p99.9": float(np.percentile(us, 99.9)), "max": float(us.max())}  # fmt: skip


def time_ticks(step, ticks: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    F = rng.normal(20, 10, ticks)
    v = rng.normal(0.2, 0.1, ticks)
    out = np.empty(ticks, dtype=np.int64)
    gc.collect()
    gc.disable()
    try:
        for k in range(ticks):
            t0 = time.perf_counter_ns()
            step(F[k], v[k])
            out[k] = time.perf_counter_ns() - t0
    finally:
        gc.enable()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=100_000)
    args = parser.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        base = comanip.compose(["agent=ddqn", "human=parametric"])
        intent = Path(tmp) / "intent.pt"
        net = IntentNet(40, [50] * 5, 0.01)
        save_checkpoint(intent, "intent", net.state_dict(), {"config": intent_settings(base)})
        policy = make_ddqn_policy(base)
        agent = Path(tmp) / "agent.pt"
        save_checkpoint(agent, "agent", {f"policy/{k}": v for k, v in policy.state_dict().items()},
                        policy_manifest(base))  # fmt: skip
        cfg = comanip.compose(["agent=ddqn", "human=parametric", f"intent.checkpoint={intent}",
                               f"agent.checkpoint={agent}"])  # fmt: skip
        ctrl = Controller.from_checkpoints(cfg)
        ctrl_export = Controller.from_export(ctrl.export(Path(tmp) / "c.npz"))
    rows = {}
    ctrl_export.reset()
    rows["runtime (NumPy export), full tick"] = percentiles(
        time_ticks(ctrl_export.step, args.ticks)
    )

    window = torch.zeros(1, 40, 2)
    obs = torch.zeros(1, 40)
    from tensordict import TensorDict

    td = TensorDict({"obs": obs}, batch_size=[1])

    def torch_tick(F, v, k=[0]):  # noqa: B006 (a tick counter)
        with torch.no_grad():
            net(window)
            if k[0] % 40 == 0:
                policy(td)
        k[0] += 1

    rows["eager torch, estimator + Q-network"] = percentiles(
        time_ticks(torch_tick, args.ticks // 4)
    )
    print(f"\n{args.ticks} ticks at batch 1 (GC off, one BLAS thread), microseconds\n")
    print("| path | median | p99 | p99.9 | max |\n|---|---:|---:|---:|---:|")
    for name, p in rows.items():
        print(
            f"| {name} | {p['median']:.0f} | {p['p99']:.0f} | {p['p99.9']:.0f} | {p['max']:.0f} |"
        )
    p = rows["runtime (NumPy export), full tick"]
    print(f"\nfloors: p99 <= 300 us: {p['p99'] <= 300}; p99.9 <= 1000 us: {p['p99.9'] <= 1000}")


if __name__ == "__main__":
    main()
