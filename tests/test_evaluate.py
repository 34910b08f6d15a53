"""The evaluator as users run it: Hydra command line, outputs, determinism, multirun."""

from __future__ import annotations

import csv
import json
import subprocess
from pathlib import Path

import forked
import numpy as np
import pytest

import comanip
from comanip.episodes.rollout import run_episodes
from comanip.evaluate import run

ROW_KEYS = [
    "controller", "human", "id", "episodes", "success_rate", "effort", "jerk", "F_ave", "v_ave",
    "movement_time", "overshoot",
]  # fmt: skip


def evaluate_cli(
    tmp_path: Path, *overrides: str, multirun: bool = False
) -> subprocess.CompletedProcess:
    args = ["comanip.evaluate"] + (["-m"] if multirun else []) + list(overrides)
    return forked.run(args, cwd=tmp_path, timeout=300)


def test_cli_writes_metrics(tmp_path):
    res = evaluate_cli(
        tmp_path, "agent=fixed_nom", "id=4", "human=parametric", "eval.episodes=12",
        "hydra.run.dir=outputs/run",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    out = tmp_path / "outputs" / "run"
    rows = json.loads((out / "metrics.json").read_text())["rows"]
    assert len(rows) == 1
    row = rows[0]
    for key in ROW_KEYS:
        assert key in row
    for key in ROW_KEYS[4:]:
        assert f"{key}_ci95" in row
    assert row["controller"] == "fixed_nom" and row["id"] == 4 and row["episodes"] == 12
    with (out / "metrics.csv").open() as f:
        csv_rows = list(csv.DictReader(f))
    assert float(csv_rows[0]["effort"]) == pytest.approx(row["effort"])
    traces = np.load(out / "traces.npz")
    assert traces["trace_F_h"].shape[0] == 12
    assert "fixed_nom" in res.stdout  # the table is printed
    assert not (Path(comanip.__file__).parent / "outputs").exists()  # nothing in the package


def test_same_seed_same_metrics_other_seed_differs(tmp_path):
    cfgs = [comanip.compose(["eval.episodes=8", f"seed={s}", "logger=none"]) for s in (3, 3, 4)]
    texts = []
    for i, cfg in enumerate(cfgs):
        run(cfg, tmp_path / str(i))
        texts.append((tmp_path / str(i) / "metrics.json").read_bytes())
    assert texts[0] == texts[1]
    assert texts[0] != texts[2]


def test_multirun_over_agents_and_ids(tmp_path):
    res = evaluate_cli(
        tmp_path, "agent=fixed_min,fixed_max", "id=4,6", "eval.episodes=4", "logger=none",
        "hydra.sweep.dir=outputs/sweep", multirun=True,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    found = sorted((tmp_path / "outputs" / "sweep").rglob("metrics.json"))
    assert len(found) == 4
    cells = {(r["controller"], r["id"]) for f in found for r in json.loads(f.read_text())["rows"]}
    assert cells == {("fixed_min", 4), ("fixed_min", 6), ("fixed_max", 4), ("fixed_max", 6)}
    # sweep folders are named by the overrides, with the seed in its own level
    assert all(f.parent.name == "seed=0" for f in found)


def test_subjects_are_spread_over_the_panel():
    cfg = comanip.prepare(comanip.compose(["eval.episodes=12"]))
    eps = run_episodes(cfg, 12, seed=0, batch=5)  # three batches
    assert sorted(eps.info["subject"].tolist()) == sorted(list(range(6)) * 2)


def test_bad_value_on_the_command_line_names_the_key(tmp_path):
    res = evaluate_cli(tmp_path, "id=5")
    assert res.returncode == 2
    assert res.stderr.strip().endswith("id: must be one of (4, 6), got 5")
    assert not (tmp_path / "outputs").exists() or not list(
        (tmp_path / "outputs").rglob("metrics.json")
    )


def test_cost_trial_of_a_recorded_trace_equals_a_hand_computation():
    """The primary cost from the trial's samples alone: P = sum |F_h v| dt, J = sum of the
    squared second difference of the 10 Hz low-passed v, each through the Pareto analysis'
    trial scalers (min-max, quantile), then w P_s + (1 - w) J_s."""
    import math

    from comanip.episodes.rollout import measure

    cfg = comanip.prepare(comanip.compose(["agent=fixed_nom", "human=parametric", "id=6"]))
    eps = run_episodes(cfg, 2, seed=3)
    got = measure(cfg, eps)
    pareto = json.loads(Path(cfg.reward.scalers).read_text())["trial_scalers"]
    dt, w = float(cfg.plant.dt), float(cfg.reward.w)
    wc = 2 * math.pi * float(cfg.env.jerk_cutoff)
    alpha = dt * wc / (1 + dt * wc)
    for i, m in enumerate(got):
        v, F = eps.trace(i, "v").astype(float), eps.trace(i, "F_h").astype(float)
        P = sum(abs(f * u) for f, u in zip(F, v, strict=True)) * dt
        vf, prev = [], 0.0
        for u in v:
            prev += alpha * (u - prev)
            vf.append(prev)
        padded = [0.0, 0.0, *vf]
        J = sum(((padded[k + 2] - 2 * padded[k + 1] + padded[k]) / dt**2) ** 2 * dt
                for k in range(len(vf)))  # fmt: skip
        P_s = min(max((P - pareto["effort_min"]) / (pareto["effort_max"] - pareto["effort_min"]),
                      0.0), 1.0)  # fmt: skip
        q = pareto["jerk_quantiles"]
        J_s = float(np.interp(J, q, np.linspace(0, 1, len(q))))
        assert m["effort"] == pytest.approx(P, rel=1e-9) and m["jerk"] == pytest.approx(J, rel=1e-6)
        assert m["effort_scaled"] == pytest.approx(P_s, rel=1e-9)
        assert m["jerk_scaled"] == pytest.approx(J_s, rel=1e-6)
        assert m["cost_trial"] == pytest.approx(w * P_s + (1 - w) * J_s, rel=1e-6)
        assert m["cost_trial"] != pytest.approx(m["cost_chunk"], rel=1e-3)  # another reading


def test_eval_w_scores_the_costs_at_its_weight_without_changing_the_episodes(tmp_path):
    from comanip.episodes.rollout import evaluate_config, scoring_config

    base = ["agent=fixed_nom", "human=parametric", "id=4", "eval.episodes=6", "eval.traces=false"]
    rows = {}
    for w in ("reward", "0.5"):
        cfg = comanip.prepare(comanip.compose([*base, f"eval.w={w}"]))
        rows[w] = evaluate_config(cfg, progress=False)[1]
        if w != "reward":  # scored at eval.w, the reward itself untouched
            assert scoring_config(cfg).reward.w == 0.5 and cfg.reward.w == 0.65
    for at_reward, at_half in zip(rows["reward"], rows["0.5"], strict=True):
        assert at_half["effort_scaled"] == at_reward["effort_scaled"]  # the same episodes
        assert at_half["cost_trial"] == pytest.approx(
            0.5 * at_half["effort_scaled"] + 0.5 * at_half["jerk_scaled"])
        assert at_reward["cost_trial"] == pytest.approx(
            0.65 * at_reward["effort_scaled"] + 0.35 * at_reward["jerk_scaled"])


@pytest.mark.parametrize("value", ["1.5", "thesis", "true"])
def test_a_bad_eval_w_names_the_key(value):
    from comanip.config import ConfigError

    with pytest.raises(ConfigError, match="eval.w"):
        comanip.compose([f"eval.w={value}"])
