"""Every logger writes under the run's ``logs/``; a missing tensorboard is one line, before
any work."""

from __future__ import annotations

import forked
import pytest

import comanip
from comanip.config import ConfigError


def test_tensorboard_without_the_extra_is_refused_at_composition(monkeypatch):
    import comanip.loggers as loggers

    real = loggers.find_spec
    monkeypatch.setattr(loggers, "find_spec", lambda name: None if name == "tensorboard"
                        else real(name))  # fmt: skip
    with pytest.raises(ConfigError, match=r"logger.kind: .*pip install -e \".\[tensorboard\]\""):
        comanip.compose(["logger=tensorboard"])


def test_tensorboard_writes_event_files_under_logs(tmp_path):
    pytest.importorskip("tensorboard")
    out = forked.run(["comanip.evaluate", "agent=fixed_nom", "human=parametric", "id=4",
                      "eval.episodes=4", "eval.traces=false", "reward.scalers=none",
                      "logger=tensorboard", f"hydra.run.dir={tmp_path / 'run'}"])  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    events = list((tmp_path / "run" / "logs").rglob("events.out.tfevents.*"))
    assert events and all(e.stat().st_size > 0 for e in events)
    assert not (tmp_path / "run" / "tensorboard").exists()


def test_an_evaluation_logs_one_table_per_run_with_the_csv_logger(tmp_path):
    out = forked.run(["comanip.evaluate", "agent=fixed_nom", "human=parametric", "id=4",
                      "eval.episodes=4", "eval.traces=false", "reward.scalers=none", "logger=csv",
                      f"hydra.run.dir={tmp_path / 'run'}"])  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    files = [p for p in (tmp_path / "run" / "logs").rglob("*") if p.is_file()]
    assert [p.name for p in files] == ["eval.csv"], files
    header, row = files[0].read_text().splitlines()
    assert {"cost_trial", "cost_chunk"} <= set(header.split(","))
    assert row.startswith("fixed_nom,parametric,4")
