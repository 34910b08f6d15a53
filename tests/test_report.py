"""``comanip.report`` on an evaluate sweep and on a train sweep: a short table of what varies
and the primary metrics, a figure whose labels say what it shows, and where it all went."""

from __future__ import annotations

import subprocess

import forked

from comanip.reporting.figures import labels_of

TINY_TRAIN = ["agent=ddqn", "human=parametric", "id=4", "agent.episodes=16", "agent.envs=8",
              "agent.warmup_frames=16", "agent.batch_size=16", "agent.updates_per_batch=2",
              "train.final_eval_episodes=4", "train.eval_episodes=4", "reward.scalers=none",
              "logger=none"]  # fmt: skip


def _table(stdout: str) -> str:
    return next(line for line in stdout.splitlines() if line.startswith("| "))


def _run(args, **kwargs) -> subprocess.CompletedProcess:
    out = forked.run(args, **kwargs)
    assert out.returncode == 0, out.stderr[-3000:]
    return out


def test_report_of_an_evaluate_sweep(tmp_path):
    sweep, out_dir = tmp_path / "sweep", tmp_path / "report"
    _run(["comanip.evaluate", "-m", "agent=fixed_min,fixed_max", "human=parametric", "id=4",
          "eval.episodes=4", "eval.traces=false", "reward.scalers=none", "logger=none",
          f"hydra.sweep.dir={sweep}"])  # fmt: skip
    out = _run(["comanip.report", f"sweep_dir={sweep}", f"hydra.run.dir={out_dir}"])
    header = _table(out.stdout)
    assert header.startswith("| agent | controller | human | id | success_rate | cost_trial | "
                             "cost_chunk |"), header  # fmt: skip
    assert "_ci95" not in header and "run" not in header.split(" | ")  # the primary ones only
    assert f"report: wrote {out_dir}: fig_sweep.png, sweep.csv, sweep.md" in out.stdout
    (axes,) = labels_of(out_dir / "fig_sweep.png")
    assert axes["xlabel"] == "cost w P + (1 - w) J (trial), 95 % interval"
    assert axes["ylabel"] == "agent"
    every = _run(["comanip.report", f"sweep_dir={sweep}", "report_all=true",
                  f"hydra.run.dir={tmp_path / 'all'}"])  # fmt: skip
    assert "cost_trial_ci95" in _table(every.stdout)


def test_report_of_a_train_sweep_over_w(tmp_path, intent_checkpoint):
    sweep, out_dir = tmp_path / "sweep", tmp_path / "report"
    _run(["comanip.train", "-m", *TINY_TRAIN, "intent=ann",
          f"intent.checkpoint={intent_checkpoint}", "reward.w=0.5,0.8",
          f"hydra.sweep.dir={sweep}"])  # fmt: skip
    out = _run(["comanip.report", f"sweep_dir={sweep}", f"hydra.run.dir={out_dir}"])
    header = _table(out.stdout)
    assert header.startswith("| reward.w | episodes | cost_ddqn | success_ddqn | cost_ann | "
                             "cost_diff |"), header  # fmt: skip
    (axes,) = labels_of(out_dir / "fig_sweep.png")
    assert axes == {"title": "2 rows of the sweep", "xlabel": "reward.w",
                    "ylabel": "held-out cost_trial"}  # fmt: skip
