"""Which CPU code paths a fit's floats depend on, and what pinning them costs: a small C-VAE
fit (a one-session panel store, 2 epochs, 1 closed-loop epoch), each run in a fresh process
(the settings are read when torch loads its libraries), side by side, rounds alternating.

    python benchmarks/kernel_paths.py [--rounds 2]

For each setting it prints the trial store's data hash, the fitted weights' tensor hash and
the fit's wall time. A hash that changes with a setting means the fit runs that library's code
path; the pinned setting (every path at AVX2) is what a fit run on another x86 machine with
AVX2 would also pick, so its hashes are the ones to compare across machines.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

PINNED = {"ATEN_CPU_CAPABILITY": "avx2", "MKL_CBWR": "AVX2,STRICT", "ONEDNN_MAX_CPU_ISA": "AVX2"}
SETTINGS = {  # name -> what the child's environment adds
    "as found": {},
    "ATen at its default path": {"ATEN_CPU_CAPABILITY": "default"},
    "MKL at its AVX2 path": {"MKL_CBWR": "AVX2,STRICT"},
    "oneDNN at SSE4.1": {"ONEDNN_MAX_CPU_ISA": "SSE41"},
    "pinned (all at AVX2)": PINNED,
}
FIT = ["human=cvae", "source.sessions=1", "human.epochs=2", "human.rollout_epochs=1",
       "human.adaptive_trials=0", "human.recovery_trials=0", "human.rollout_gain=replay",
       "task.time_limit=8", "intent=none"]  # fmt: skip


def child(cache: str) -> None:
    """Collect the store into ``cache``, fit, and print one JSON line of what came out."""
    import torch

    import comanip
    from comanip.artifacts.checkpoints import tensor_hash
    from comanip.stages.fit_human import fit_model
    from comanip.stages.resolve import prepare, resolve_store

    quiet = {"say": lambda *_: None}
    given = [*FIT, f"paths.cache={cache}"]
    cfg = prepare(comanip.compose(given), skip=("human", "intent", "agent"), **quiet)
    store = resolve_store(cfg, progress=False, **quiet)
    start = time.perf_counter()
    model = fit_model(comanip.compose([*given, f"reward.scalers={cfg.reward.scalers}"]), store,
                      progress=False)[0]  # fmt: skip
    print(json.dumps({"store": store.data_hash[:12], "fit": tensor_hash(model.state_dict())[:12],
                      "seconds": time.perf_counter() - start,
                      "capability": torch.backends.cpu.get_cpu_capability()}))  # fmt: skip


def run(name: str, folder: str) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
           "WANDB_MODE": "offline", **SETTINGS[name]}  # fmt: skip
    for key in PINNED:  # a setting the caller exported would hide the one measured
        if key not in SETTINGS[name]:
            env.pop(key, None)
    cache = tempfile.mkdtemp(dir=folder)
    out = subprocess.run([sys.executable, __file__, "--child", cache], env=env, check=True,
                         capture_output=True, text=True).stdout  # fmt: skip
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        return child(args.child)
    rows: dict[str, list[dict]] = {name: [] for name in SETTINGS}
    with tempfile.TemporaryDirectory(prefix="kernel-paths-") as folder:
        for r in range(args.rounds):
            for name in SETTINGS:
                rows[name].append(run(name, folder))
                print(f"round {r + 1}: {name}: {rows[name][-1]}", flush=True)
    print(f"\n{'setting':28s} {'ISA':8s} {'store':13s} {'fit':13s} fit seconds")
    for name, got in rows.items():
        same = {(g["store"], g["fit"]) for g in got}
        hashes = " / ".join(f"{s} {f}" for s, f in sorted(same))
        seconds = ", ".join(f"{g['seconds']:.1f}" for g in got)
        print(f"{name:28s} {got[0]['capability']:8s} {hashes:27s} {seconds}")


if __name__ == "__main__":
    main()
