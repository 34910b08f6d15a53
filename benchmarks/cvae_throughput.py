"""Env ticks per second with the C-VAE person and the ANN intent estimator, N = 1024 vs 1.

    python benchmarks/cvae_throughput.py [--steps 5]

Weights do not change the cost, so both networks are freshly initialized ones of the default
shapes, saved as temporary checkpoints. Each tick steps the decoder's LSTM once (its state
carried), never re-running it over the window.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import torch
from _common import env_rate, untrained_person

import comanip
from comanip.artifacts.checkpoints import save_checkpoint
from comanip.intent.estimator import IntentNet
from comanip.intent.estimator import fit_settings as intent_settings


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5)
    args = parser.parse_args()
    base = comanip.compose(["human=cvae", "agent=ann"])
    with tempfile.TemporaryDirectory() as tmp:
        human, intent = Path(tmp) / "human.pt", Path(tmp) / "intent.pt"
        untrained_person(human, base)
        save_checkpoint(intent, "intent", IntentNet(40, [50] * 5, 0.01).state_dict(),
                        {"config": intent_settings(base)})  # fmt: skip
        cfg = comanip.compose(["human=cvae", f"human.checkpoint={human}", "agent=ann",
                               f"intent.checkpoint={intent}"])  # fmt: skip
        one = env_rate(cfg, 1, args.steps * 4)
        many = env_rate(cfg, 1024, args.steps)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    print("| human=cvae, intent=ann | ticks/s | x N = 1 |")
    print("|---|---:|---:|")
    print(f"| N = 1 | {one:,.0f} | 1.0 |")
    print(f"| N = 1024 | {many:,.0f} | {many / one:,.0f} |")


if __name__ == "__main__":
    main()
