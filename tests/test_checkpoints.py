"""Checkpoints you can trust, bad input everywhere, and secrets that stay out of run dirs."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import forked
import pytest
import torch

import comanip
from comanip.artifacts.checkpoints import CheckpointError, load_checkpoint, save_checkpoint
from comanip.utils import atomic_write

STATE = {"w": torch.arange(4.0)}


def test_exception_mid_save_keeps_the_previous_checkpoint_and_no_temporary(tmp_path):
    path = tmp_path / "agent.pt"
    save_checkpoint(path, "agent", STATE, {"config": {}})

    def broken(p):
        p.write_bytes(b"half a checkpoint")
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError, match="disk on fire"):
        atomic_write(path, broken)
    state, _ = load_checkpoint(path, "agent")
    assert torch.equal(state["w"], STATE["w"])
    assert [p.name for p in tmp_path.iterdir()] == ["agent.pt"]


def test_killed_save_keeps_the_previous_checkpoint_and_its_temporary_is_swept(tmp_path):
    path = tmp_path / "agent.pt"
    save_checkpoint(path, "agent", STATE, {"config": {}})
    script = textwrap.dedent(f"""
        import time
        from pathlib import Path
        from comanip.utils import atomic_write
        def slow(p):
            p.write_bytes(b"x" * 1000)
            time.sleep(60)
        atomic_write(Path({str(path)!r}), slow)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script])
    deadline = time.time() + 60
    while not list(tmp_path.glob(".*.tmp")) and time.time() < deadline:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert list(tmp_path.glob(".*.tmp")), "the writer was killed mid-write"
    state, _ = load_checkpoint(path, "agent")  # the previous one is intact
    assert torch.equal(state["w"], STATE["w"])
    save_checkpoint(path, "agent", {"w": torch.zeros(2)}, {"config": {}})
    assert not list(tmp_path.glob(".*.tmp"))


def test_corrupt_checkpoint_is_a_clear_error(tmp_path):
    path = tmp_path / "agent.pt"
    save_checkpoint(path, "agent", STATE, {"config": {}})
    path.write_bytes(path.read_bytes()[:50])
    with pytest.raises(CheckpointError, match="cannot be read"):
        load_checkpoint(path, "agent")


def test_checkpoint_of_another_kind_is_refused(tmp_path):
    path = tmp_path / "intent.pt"
    save_checkpoint(path, "intent", STATE, {"config": {}})
    with pytest.raises(CheckpointError, match="'intent' checkpoint, not a 'agent'"):
        load_checkpoint(path, "agent")


def test_loading_never_unpickles_objects(tmp_path):
    path = tmp_path / "evil.pt"

    class Boom:
        def __reduce__(self):
            return (os.system, ("echo pwned",))

    torch.save({"format": "comanip-ckpt/1", "kind": "agent", "manifest": "{}",
                "state": {"x": Boom()}}, path)  # fmt: skip
    with pytest.raises(CheckpointError, match="holds objects other than tensors") as err:
        load_checkpoint(path, "agent")
    assert "weights_only" not in str(err.value)  # torch's advice to switch it off is not ours


def test_manifest_has_versions_and_hashes(tmp_path):
    path = tmp_path / "a.pt"
    save_checkpoint(path, "agent", STATE, {"config": {"hidden": [4]}, "data_hash": "abc"})
    _, manifest = load_checkpoint(path, "agent")
    assert {"torch", "torchrl", "tensordict", "python"} <= set(manifest["versions"])
    assert manifest["data_hash"] == "abc"


def test_manifest_says_which_kernels_made_it(tmp_path, monkeypatch):
    monkeypatch.setenv("MKL_CBWR", "AVX2,STRICT")
    monkeypatch.delenv("ONEDNN_MAX_CPU_ISA", raising=False)
    path = save_checkpoint(tmp_path / "a.pt", "agent", STATE, {"config": {}})
    kernels = load_checkpoint(path, "agent")[1]["kernels"]
    assert kernels["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert kernels["threads"] == torch.get_num_threads() and kernels["cpu"]
    assert kernels["settings"]["MKL_CBWR"] == "AVX2,STRICT"
    assert "ONEDNN_MAX_CPU_ISA" not in kernels["settings"]  # only what is set


def test_kernels_are_described_in_one_line():
    from comanip.artifacts.checkpoints import describe_kernels

    kernels = {"cpu": "Some CPU", "torch_cpu_capability": "AVX2", "threads": 1,
               "settings": {"MKL_CBWR": "AVX2,STRICT"}}  # fmt: skip
    assert describe_kernels(kernels) == "AVX2 kernels, 1 thread(s), Some CPU (MKL_CBWR=AVX2,STRICT)"
    assert "none set" in describe_kernels({**kernels, "settings": {}})
    assert "not recorded" in describe_kernels(None)  # a checkpoint from before the record


def _cli(tmp_path, *args, env=None):
    return forked.run([*args, f"hydra.run.dir={tmp_path / 'run'}"], env=env)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            [
                "comanip.evaluate",
                "agent=ddqn",
                "human=parametric",
                "intent=none",
                "agent.checkpoint=/nonexistent/final.pt",
            ],
            "no file at",
        ),  # fmt: skip
        (["comanip.analyze", "data.store=/nonexistent/store"], "no trial store"),
        (["comanip.evaluate", "eval.episodes=many"], "eval.episodes"),
    ],
)
def test_bad_input_is_one_clear_line_and_no_partial_output(tmp_path, args, message):
    out = _cli(tmp_path, *args)
    assert out.returncode in (1, 2) and message in out.stderr
    run = tmp_path / "run"
    written = [p for p in run.rglob("*") if p.is_file() and ".hydra" not in p.parts
               and p.suffix != ".log"] if run.exists() else []  # fmt: skip
    assert written == []


def test_wrong_kind_checkpoint_for_evaluate(tmp_path, intent_checkpoint):
    out = _cli(tmp_path, "comanip.evaluate", "agent=ddqn", "human=parametric", "intent=none",
               f"agent.checkpoint={intent_checkpoint}")  # fmt: skip
    assert out.returncode == 2 and "not a 'agent' checkpoint" in out.stderr


def test_canary_api_key_is_nowhere_in_the_run_dir(tmp_path):
    canary = "canary-0123456789abcdef0123456789abcdef01234567"
    env = dict(os.environ, WANDB_API_KEY=canary, WANDB_MODE="offline")
    out = _cli(
        tmp_path,
        "comanip.evaluate",
        "agent=fixed_nom",
        "id=4",
        "eval.episodes=4",
        "logger=wandb",
        "logger.mode=offline",
        f"logger.api_key={canary}",
        env=env,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    files = [p for p in (tmp_path / "run").rglob("*") if p.is_file()]
    assert any(p.name == "overrides.yaml" for p in files)
    leaks = [p for p in files if canary.encode() in p.read_bytes()]
    assert leaks == []
    assert canary not in out.stdout


def test_compose_refuses_a_value_of_the_wrong_type():
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException):
        comanip.compose(["agent=ddqn", "agent.episodes=lots"])


# ------------------------------------------------------------------ integrity on load
def _flip_one_byte_of_the_weights(path):
    data = bytearray(path.read_bytes())
    needle = STATE["w"].numpy().tobytes()  # the tensor's bytes as torch.save stored them
    at = bytes(data).index(needle)
    data[at + 5] ^= 0x01
    path.write_bytes(bytes(data))


def test_a_flipped_byte_is_refused_with_the_path_and_the_fix(tmp_path):
    path = tmp_path / "a.pt"
    save_checkpoint(path, "agent", STATE, {"config": {}})
    _flip_one_byte_of_the_weights(path)
    with pytest.raises(CheckpointError, match="altered after it was written") as err:
        load_checkpoint(path, "agent")
    assert str(path) in str(err.value) and "delete it" in str(err.value)


def test_nan_weights_are_refused(tmp_path):
    path = tmp_path / "a.pt"
    save_checkpoint(path, "agent", {"w": torch.tensor([1.0, float("nan")])}, {"config": {}})
    with pytest.raises(CheckpointError, match="w holds NaN or inf"):
        load_checkpoint(path, "agent")


@pytest.mark.parametrize(
    ("payload", "match"),
    [
        (b"", "cannot be read"),
        ({"format": "comanip-ckpt/1", "kind": "agent", "manifest": "{}", "state": {}},
         "manifest has no config"),
        ({"format": "comanip-ckpt/1", "kind": "agent", "manifest": "[1", "state": {}},
         "no valid manifest"),
        ({"format": "comanip-ckpt/1", "kind": "agent"}, "no valid manifest"),
    ],
    ids=["zero_length", "manifest_empty", "manifest_not_json", "no_state"],
)
def test_broken_checkpoints_are_one_clear_error(tmp_path, payload, match):
    path = tmp_path / "a.pt"
    if isinstance(payload, bytes):
        path.write_bytes(payload)
    else:
        torch.save(payload, path)
    with pytest.raises(CheckpointError, match=match):
        load_checkpoint(path, "agent")


def test_nan_intent_weights_do_not_pass_for_fixed_nom(tmp_path, intent_checkpoint):
    """One NaN weight in the intent net once made agent=ann report fixed_nom's numbers."""
    state, manifest = load_checkpoint(intent_checkpoint, "intent")
    state = {k: v.clone() for k, v in state.items()}
    first = next(k for k, v in state.items() if v.is_floating_point() and v.dim() == 2)
    state[first][0, 0] = float("nan")
    bad = tmp_path / "intent.pt"
    save_checkpoint(bad, "intent", state, manifest)
    out = _cli(tmp_path, "comanip.evaluate", "agent=ann", "human=parametric", "eval.episodes=4",
               f"intent.checkpoint={bad}")  # fmt: skip
    assert out.returncode == 2, out.stderr[-2000:]
    assert out.stderr.strip().count("\n") == 0 and "holds NaN or inf" in out.stderr


def test_early_stopping_keeps_the_best_weights_and_stops_after_patience():
    from comanip.utils import EarlyStopping

    net = torch.nn.Linear(1, 1)
    stopper = EarlyStopping(patience=2)
    stops = []
    for k, loss in enumerate([3.0, 1.0, 2.0, 1.5, 0.5]):
        with torch.no_grad():
            net.weight.fill_(float(k))
        stops.append(stopper.step(loss, net))
    assert stops == [False, False, False, True, False]
    stopper.restore(net)
    assert float(net.weight.detach()) == 4.0  # the epoch of loss 0.5
    assert not any(EarlyStopping(0).step(x, net) for x in [1.0, 2.0, 3.0, 4.0])  # 0: never


def test_written_files_follow_the_users_umask(tmp_path):
    old = os.umask(0o022)
    try:
        path = save_checkpoint(tmp_path / "a.pt", "agent", STATE, {"config": {}})
        assert path.stat().st_mode & 0o777 == 0o644  # not mkstemp's 0600
        os.umask(0o077)
        path = save_checkpoint(tmp_path / "b.pt", "agent", STATE, {"config": {}})
        assert path.stat().st_mode & 0o777 == 0o600
    finally:
        os.umask(old)
