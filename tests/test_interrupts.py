"""Ctrl-C and SIGTERM: one line, exit status 130 / 143, a training run's state saved and
resumable, no traceback."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import forked
import pytest

from comanip.artifacts.checkpoints import load_checkpoint

TRAIN = ["agent=ddqn", "human=parametric", "id=4", "agent.envs=4", "agent.batch_size=32",
         "agent.memory=2000", "agent.hidden=[16,16]", "agent.updates_per_batch=4",
         "agent.warmup_frames=64", "agent.episodes=100000", "train.eval_every=0",
         "train.checkpoint_every=0", "train.final_eval_episodes=4", "train.eval_episodes=4",
         "reward.scalers=none", "intent=none", "logger=csv"]  # fmt: skip


def _ctrl_c_reaches_it() -> None:
    """A command started in the background of a shell inherits Ctrl-C ignored (and Python then
    leaves it ignored, as it should): the commands tested here get it back, whoever ran pytest."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture
def started():
    """The commands a test starts, killed when it ends however it ends (a failed wait must not
    leave a 100000-episode training running beside the rest of the suite)."""
    procs: list[subprocess.Popen] = []
    yield procs
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def _start(started: list, run: Path, *extra: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "comanip.train", *TRAIN, *extra,
                             f"hydra.run.dir={run}"], text=True, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, preexec_fn=_ctrl_c_reaches_it)  # fmt: skip
    started.append(proc)
    return proc


def _wait_for_training(run: Path, proc: subprocess.Popen, timeout: float = 180) -> None:
    deadline = time.time() + timeout
    while not list((run / "logs").rglob("*episodes*")):  # a first batch has been logged
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        assert time.time() < deadline, "training did not start"
        time.sleep(0.2)
    time.sleep(0.5)


def test_training_interrupted_saves_its_state_in_one_line(tmp_path, started):
    """Ctrl-C (130) and SIGTERM (143), two runs side by side; each resumes from its state."""
    signals = {"int": (signal.SIGINT, 130), "term": (signal.SIGTERM, 143)}
    procs = {name: _start(started, tmp_path / name) for name in signals}
    resumes = {}
    for name, (sig, code) in signals.items():
        run, proc = tmp_path / name, procs[name]
        _wait_for_training(run, proc)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
        lines = [line for line in err.strip().splitlines() if line.strip()]
        assert proc.returncode == code, err[-3000:]
        assert "Traceback" not in err and len(lines) == 1, err[-3000:]
        last = run / "checkpoints" / "last.pt"
        assert f"last checkpoint {last}; resume with train.resume={last}" in lines[0]
        state, _ = load_checkpoint(last, "agent")
        episodes = int(state["counters"]["episodes"])
        assert episodes > 0
        # it resumes from there (and stops at the budget it is now given)
        resumes[name] = (last, episodes, forked.start(
            ["comanip.train", *TRAIN, f"agent.episodes={episodes + 4}", f"train.resume={last}",
             f"hydra.run.dir={tmp_path / (name + '-resumed')}"]))  # fmt: skip
    for last, episodes, proc in resumes.values():
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err[-3000:]
        assert f"resumed {last} at {episodes} episodes" in out


@pytest.mark.parametrize(("sig", "code", "line"), [(signal.SIGINT, 130, "comanip: interrupted"),
                                                   (signal.SIGTERM, 143, "comanip: terminated")])
def test_any_command_interrupted_is_one_line(tmp_path, started, sig, code, line):
    run = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "comanip.evaluate", "agent=fixed_nom",
                             "human=parametric", "reward.scalers=none", "eval.episodes=50000",
                             f"hydra.run.dir={run}"], text=True, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, preexec_fn=_ctrl_c_reaches_it)  # fmt: skip
    started.append(proc)
    deadline = time.time() + 120
    while not run.exists():  # Hydra has composed the config and made the run dir
        assert proc.poll() is None and time.time() < deadline, proc.communicate()[1][-3000:]
        time.sleep(0.05)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err[-3000:]
    assert [x for x in err.strip().splitlines() if x.strip()] == [line], err[-3000:]
    assert not (run / "metrics.json").exists()  # nothing half-written


DROPPED = """
import signal, sys, time
from comanip.utils import entry

class Drops:  # an interrupt raised in a finalizer: Python drops it (as in an import's lock)
    def __del__(self):
        signal.raise_signal(signal.{sig})

def main():
    Drops()
    time.sleep(20)
    print("ran on")

entry(main)
"""


@pytest.mark.parametrize(("sig", "code", "line"), [("SIGINT", 130, "comanip: interrupted"),
                                                   ("SIGTERM", 143, "comanip: terminated")])
def test_an_interrupt_python_drops_is_sent_again(sig, code, line):
    """CI once sent Ctrl-C while the command was importing: the interrupt landed in a weakref
    callback of the import lock, Python dropped it, and the evaluation ran to its end."""
    proc = subprocess.run([sys.executable, "-c", DROPPED.format(sig=sig)], capture_output=True,
                          text=True, timeout=60, preexec_fn=_ctrl_c_reaches_it)  # fmt: skip
    assert proc.returncode == code, proc.stderr[-3000:]
    assert "ran on" not in proc.stdout
    assert [x for x in proc.stderr.strip().splitlines() if x.strip()] == [line], proc.stderr
