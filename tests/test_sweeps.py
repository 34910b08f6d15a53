"""Hydra multiruns of the trainer through the joblib and submitit_local launchers, gathered
by ``comanip.report`` into one table."""

from __future__ import annotations

import subprocess
import sys

import pytest

TINY = ["agent=ddqn", "human=parametric", "id=4", "agent.envs=4", "agent.batch_size=32",
        "agent.memory=2000", "agent.hidden=[16,16]", "agent.updates_per_batch=4",
        "agent.warmup_frames=64", "agent.episodes=6", "train.eval_every=0",
        "train.final_eval_episodes=4", "train.eval_episodes=4", "logger=csv"]  # fmt: skip


def _run(args, timeout=900):
    out = subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True,
                         timeout=timeout)  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    return out


# the third-party launchers a cluster user reaches for (comanip's own, the default, runs in
# tests/test_commands.py and tests/test_report.py)
@pytest.mark.parametrize("launcher", [pytest.param("joblib", marks=pytest.mark.slow),
                                      pytest.param("submitit_local", marks=pytest.mark.slow)])
def test_multirun_of_two_jobs_and_the_report(launcher, tmp_path, intent_checkpoint):
    sweep = tmp_path / "sweep"
    extra = ["hydra.launcher.n_jobs=2"] if launcher == "joblib" else [
        "hydra.launcher.timeout_min=15", "hydra.launcher.cpus_per_task=1"]  # fmt: skip
    _run(["comanip.train", "-m", *TINY, f"intent.checkpoint={intent_checkpoint}",
          "reward.w=0.5,0.8", f"hydra/launcher={launcher}", *extra,
          f"hydra.sweep.dir={sweep}"])  # fmt: skip
    runs = sorted(p.parent.parent for p in sweep.rglob(".hydra/overrides.yaml"))
    assert len(runs) == 2
    assert all("reward.w=" in str(r) and "seed=0" in str(r) for r in runs)  # named by overrides
    assert all((r / "train_metrics.json").exists() for r in runs)
    report_dir = tmp_path / "report"
    _run(["comanip.report", f"sweep_dir={sweep}", f"hydra.run.dir={report_dir}"])
    table = (report_dir / "sweep.csv").read_text().splitlines()
    assert len(table) == 3 and "cost_ddqn" in table[0]
    assert (report_dir / "fig_sweep.png").stat().st_size > 0
