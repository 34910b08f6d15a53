"""Env ticks per second, the eager tick vs the compiled one (``env.compile=true``), one run.

    python benchmarks/compiled_tick.py [--steps 20] [--rounds 3] [--sizes 1024]

Three setups (the parametric person alone; with the ANN estimator; the C-VAE person with the
estimator), each size, eager and compiled envs built side by side and measured alternately
for ``--rounds`` rounds (the machines are noisy). The first compiled decision (an env's
second: its first runs eagerly) is timed apart: it compiles, once per process, setup and size
(``env.compile_ticks`` ticks a graph). Networks are freshly initialized ones of the default
shapes (weights do not change the cost). Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch
from _common import NOMINAL, env_rate, untrained_person

import comanip
from comanip.artifacts.checkpoints import save_checkpoint
from comanip.intent.estimator import IntentNet
from comanip.intent.estimator import fit_settings as intent_settings


def setups(tmp: Path) -> dict[str, list[str]]:
    base = comanip.compose(["human=cvae", "agent=ann"])
    human, intent = tmp / "human.pt", tmp / "intent.pt"
    untrained_person(human, base)
    save_checkpoint(intent, "intent", IntentNet(40, [50] * 5, 0.01).state_dict(),
                    {"config": intent_settings(base)})  # fmt: skip
    estimator = ["agent=ann", f"intent.checkpoint={intent}"]
    return {"parametric, intent=none": ["agent=ann", "intent=none"],
            "parametric + estimator": estimator,
            "C-VAE + estimator": [*estimator, "human=cvae", f"human.checkpoint={human}"]}


def first_decision(cfg, n: int) -> float:
    """Seconds of a new env's first compiled decision (its second: an env's first decision
    runs eagerly), where the process compiles the graph, once."""
    env = comanip.make_env(cfg, batch_size=n, prepare=True)
    td = env.step(env.reset().set("action", torch.full((n,), NOMINAL)))["next"]
    start = time.perf_counter()
    env.step(td.set("action", torch.full((n,), NOMINAL)))
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--sizes", type=int, nargs="+", default=[1024])
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, overrides in setups(Path(tmp)).items():
            cfgs = {on: comanip.compose([*overrides, f"env.compile={on}"]) for on in (False, True)}
            for n in args.sizes:
                compile_s = first_decision(cfgs[True], n)
                rates: dict[bool, list[float]] = {False: [], True: []}
                for _ in range(args.rounds):
                    for on in (False, True):
                        rates[on].append(env_rate(cfgs[on], n, args.steps))
                rows.append((name, n, rates[False], rates[True], compile_s))
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    print("| setup | N | eager ticks/s | compiled ticks/s | x | compiling (s) |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, n, eager, fast, compile_s in rows:
        ratio = sum(fast) / sum(eager)
        print(f"| {name} | {n} | {' / '.join(f'{r:,.0f}' for r in eager)} | "
              f"{' / '.join(f'{r:,.0f}' for r in fast)} | {ratio:.2f} | {compile_s:.1f} |")


if __name__ == "__main__":
    main()
