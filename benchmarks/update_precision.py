"""One Double DQN update (the trainer's factories: the thesis' 200-500-200-100 network, batch
512, fused Adam, gradient clipping) in fp32 and under bf16 autocast, side by side in one
process, on this CPU; prints whether oneDNN has native bf16 here (what ``agent.precision=auto``
reads).

    python benchmarks/update_precision.py [--updates 50] [--rounds 3] [overrides ...]

A CPU without native bf16 (AVX2: no AVX-512 BF16, no AMX) emulates it, and the "fast" path is
then the slow one. The samples are random observations in the observation spec's shape (what an
update costs does not depend on their values); rounds alternate the two paths so that the
machine's drift falls on both.
"""

from __future__ import annotations

import argparse
import logging
import time

import torch
from tensordict import TensorDict

import comanip
from comanip.agents.policies import native_bf16
from comanip.stages.train import autocast, make_parts


def fake_sample(n: int, obs_dim: int, n_actions: int, gen: torch.Generator) -> TensorDict:
    """A replay sample of ``n`` transitions with random observations and actions."""
    action = torch.randint(n_actions, (n,), generator=gen)
    nxt = {"obs": torch.randn(n, obs_dim, generator=gen), "reward": torch.randn(n, 1),
           "done": torch.zeros(n, 1, dtype=torch.bool),
           "terminated": torch.zeros(n, 1, dtype=torch.bool)}  # fmt: skip
    return TensorDict({"obs": torch.randn(n, obs_dim, generator=gen),
                       "action": action,
                       "next": nxt}, batch_size=[n])  # fmt: skip


def ms_per_update(cfg, loss, optim, sample: TensorDict, updates: int) -> float:
    params = list(loss.parameters())
    start = time.perf_counter()
    for _ in range(updates):
        with autocast(cfg, torch.device("cpu")):
            out = loss(sample)
        optim.zero_grad(set_to_none=True)
        out["loss"].float().backward()
        torch.nn.utils.clip_grad_norm_(params, float(cfg.agent.grad_clip), foreach=True)
        optim.step()
    return 1000 * (time.perf_counter() - start) / updates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=50, help="timed updates a round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    print(f"torch {torch.__version__}, CPU capability {torch.backends.cpu.get_cpu_capability()},"
          f" native bf16 (oneDNN): {native_bf16(torch.device('cpu'))}, "
          f"{torch.get_num_threads()} threads")  # fmt: skip
    parts, samples = {}, {}
    for precision in ("fp32", "bf16"):
        cfg = comanip.prepare(comanip.compose(["agent=ddqn", "id=6", "logger=none",
                                               f"agent.precision={precision}",
                                               *args.overrides]))  # fmt: skip
        env = comanip.make_env(cfg, batch_size=2, seed=0)
        _, _, loss, _, optim = make_parts(cfg, env)
        obs_dim = env.observation_spec["obs"].shape[-1]
        gen = torch.Generator().manual_seed(0)
        samples[precision] = fake_sample(int(cfg.agent.batch_size), obs_dim,
                                         len(cfg.env.multipliers), gen)  # fmt: skip
        parts[precision] = (cfg, loss, optim)
        ms_per_update(cfg, loss, optim, samples[precision], 5)  # warm-up
    times = {p: [] for p in parts}
    for _ in range(args.rounds):
        for p, (cfg, loss, optim) in parts.items():
            times[p].append(ms_per_update(cfg, loss, optim, samples[p], args.updates))
    for p, ts in times.items():
        print(f"{p}: {' / '.join(f'{t:.1f}' for t in ts)} ms per update")
    ratio = min(times["bf16"]) / min(times["fp32"])
    print(f"bf16 / fp32 (best rounds): {ratio:.2f}")


if __name__ == "__main__":
    main()
