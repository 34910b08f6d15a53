"""Progress reaches every sink: off a terminal, the bars become log lines in Hydra's job log."""

from __future__ import annotations

import logging
import os

import forked

from comanip.progress import Progress, duration


def test_off_a_terminal_progress_is_log_lines(caplog, monkeypatch):
    monkeypatch.setenv("COMANIP_PROGRESS_EVERY", "0")
    with caplog.at_level(logging.INFO, logger="comanip.progress"):
        bar = Progress(range(4), desc="fit", unit="epochs")
        for _ in bar:
            bar.set_postfix(loss="0.1")
    lines = [r.getMessage() for r in caplog.records]
    assert lines[0] == "fit: started (4 epochs)"
    assert any(line.startswith("fit: 2/4 epochs (50 %)") and "loss=0.1" in line for line in lines)
    assert "ETA" in lines[2] and lines[-1].startswith("fit: done, 4/4 epochs (100 %) in ")


def test_a_nested_stage_stays_silent(caplog):
    with caplog.at_level(logging.INFO, logger="comanip.progress"):
        for _ in Progress(range(3), desc="inner", disable=True):
            pass
    assert not caplog.records


def test_durations_read_as_people_say_them():
    assert [duration(s) for s in (4.2, 75, 3 * 3600 + 120)] == ["4 s", "1 min 15 s", "3 h 2 min"]


def test_commands_with_stdout_redirected_log_progress_into_the_job_log(tmp_path, intent_checkpoint):
    runs = {
        "collect": ["source.sessions=1"],
        "fit_intent": ["source.sessions=1", "intent.epochs=3"],
        "train": ["agent=ddqn", "human=parametric", "intent=ann",
                  f"intent.checkpoint={intent_checkpoint}", "id=4", "agent.episodes=16",
                  "agent.envs=8", "agent.warmup_frames=16", "agent.batch_size=16",
                  "agent.updates_per_batch=2", "train.final_eval_episodes=4",
                  "train.eval_episodes=4", "reward.scalers=none", "logger=none"],
    }  # fmt: skip
    env = dict(os.environ, COMANIP_PROGRESS_EVERY="0")
    procs = {}
    for command, args in runs.items():
        # stdout a file, not a terminal, as under nohup or Slurm
        procs[command] = forked.start([f"comanip.{command}", *args,
                                       f"hydra.run.dir={tmp_path / command}"], env=env, merge=True)
    for command, proc in procs.items():
        out, _ = proc.communicate(timeout=600)
        assert proc.returncode == 0, out[-3000:]
        log = (tmp_path / command / f"{command}.log").read_text()
        progress = [line for line in log.splitlines() if "[comanip.progress]" in line]
        assert any(" started (" in line for line in progress), (command, log[-2000:])
        assert any("/s" in line and "%" in line for line in progress), (command, log[-2000:])
        assert any(": done, " in line for line in progress), (command, log[-2000:])
        assert f"{command}: wrote {tmp_path / command}" in log  # and where it wrote
