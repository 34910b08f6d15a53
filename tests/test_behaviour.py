"""The same seeds give the same outputs: hashes of what the pipeline produces, kept in
``tests/golden/behaviour.json``, so that a refactor (moving modules, building components
from their schemas) is proven not to change behaviour.

Regenerate only for a change that is *meant* to change outputs, and say so in its commit:
``COMANIP_REGOLDEN=1 python -m pytest tests/test_behaviour.py`` (this CPU family's entry;
``COMANIP_REGOLDEN_FAMILY=AVX2`` names another).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import pytest
import torch

import comanip
from comanip.artifacts.checkpoints import load_checkpoint, save_checkpoint, tensor_hash
from comanip.collect import run as collect
from comanip.evaluate import run as evaluate
from comanip.stages.train import run as train

GOLDEN = Path(__file__).parent / "golden" / "behaviour.json"
EVAL = ["human=parametric", "id=4", "eval.episodes=32", "eval.traces=false",
        "reward.scalers=none", "logger=none"]  # fmt: skip
TINY = ["agent=ddqn", "human=parametric", "id=4", "agent.envs=4", "agent.batch_size=32",
        "agent.memory=2000", "agent.hidden=[16,16]", "agent.updates_per_batch=4",
        "agent.warmup_frames=64", "agent.target_sync_episodes=3", "agent.episodes=8",
        "train.eval_every=0", "train.final_eval_episodes=4", "train.eval_episodes=4",
        "train.progress=false", "reward.scalers=none", "logger=none"]  # fmt: skip


def rounded(value):
    """Numbers to 9 significant digits (float32 exact), so the hash is of the results and
    not of how a float was printed."""
    if isinstance(value, dict):
        return {k: rounded(v) for k, v in value.items()}
    if isinstance(value, list):
        return [rounded(v) for v in value]
    if isinstance(value, float):
        return float(f"{value:.9g}")
    return value


def digest(obj) -> str:
    return hashlib.sha256(json.dumps(rounded(obj), sort_keys=True).encode()).hexdigest()[:16]


def seeded_checkpoint(path: Path, kind: str, module: torch.nn.Module, config: dict,
                      **manifest) -> Path:  # fmt: skip
    save_checkpoint(path, kind, module.state_dict(), {"config": config, **manifest})
    return path


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    """Intent and C-VAE checkpoints with seeded (untrained) weights: the same every run."""
    from comanip.humans.cvae import build
    from comanip.humans.cvae import fit_settings as human_settings
    from comanip.intent.estimator import IntentNet
    from comanip.intent.estimator import fit_settings as intent_settings

    folder = tmp_path_factory.mktemp("behaviour")
    cfg = comanip.compose(["human=cvae"])
    torch.manual_seed(0)
    net = IntentNet(cfg.intent.window, list(cfg.intent.hidden), cfg.intent.leaky_slope)
    intent = seeded_checkpoint(folder / "intent.pt", "intent", net, intent_settings(cfg))
    torch.manual_seed(0)
    model = build(human_settings(cfg), n_subjects=6)  # a vector per subject of the panel
    human = seeded_checkpoint(folder / "human.pt", "human", model, human_settings(cfg),
                              subjects=list(range(6)))  # fmt: skip
    return {"intent": intent, "human": human}


def outputs(checkpoints, tmp: Path) -> dict[str, str]:
    store = collect(comanip.compose([f"data.store={tmp / 'store'}", "source.sessions=1"]))
    out = {"trial_store": store.data_hash}
    cells = {
        "fixed_nom": ["agent=fixed_nom"],
        "ann": ["agent=ann", f"intent.checkpoint={checkpoints['intent']}"],
        "cvae": ["agent=fixed_nom", "human=cvae", f"human.checkpoint={checkpoints['human']}"],
    }
    for name, extra in cells.items():
        evaluate(comanip.compose([*EVAL, *extra]), tmp / name)
        out[f"metrics_{name}"] = digest(json.loads((tmp / name / "metrics.json").read_text()))
    cfg = comanip.compose([*TINY, f"intent.checkpoint={checkpoints['intent']}"])
    train(cfg, tmp / "train")
    state, _ = load_checkpoint(tmp / "train" / "checkpoints" / "final.pt", "agent")
    out["training_parameters"] = tensor_hash({k: v for k, v in state.items()
                                              if k.startswith("policy/")})[:16]  # fmt: skip
    return out


def kernels(golden: dict) -> str:
    """The golden entry of this CPU: torch's kernels differ in their last bits between CPU
    families (AVX2 against AVX-512), and a closed loop carries those bits into every output.
    ``default``: the machine the outputs were first recorded on; another family has its own."""
    family = torch.backends.cpu.get_cpu_capability()
    return family if family in golden else "default"


def test_same_seeds_give_the_recorded_outputs(checkpoints, tmp_path):
    got = outputs(checkpoints, tmp_path)
    golden = json.loads(GOLDEN.read_text())
    if os.environ.get("COMANIP_REGOLDEN"):  # this CPU family's entry (docstring of kernels)
        golden[os.environ.get("COMANIP_REGOLDEN_FAMILY", kernels(golden))] = got
        GOLDEN.write_text(json.dumps(golden, indent=2) + "\n")
    assert got == golden[kernels(golden)]
