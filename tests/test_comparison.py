"""The controller grid: figures exist, tables agree with metrics.json, claims are stated."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch

import comanip
from comanip.agents import fit_obs_norm, make_ddqn_policy, policy_manifest
from comanip.checkpoints import save_checkpoint
from comanip.comparison import bootstrap_ci
from comanip.evaluate import run


@pytest.fixture(scope="module")
def agent_checkpoint(tmp_path_factory):
    cfg = comanip.compose(["agent=ddqn", "human=parametric"])
    policy = make_ddqn_policy(cfg)
    torch.manual_seed(0)
    fit_obs_norm(policy, torch.randn(64, 40))
    path = tmp_path_factory.mktemp("agent") / "final.pt"
    save_checkpoint(path, "agent", {f"policy/{k}": v for k, v in policy.state_dict().items()},
                    policy_manifest(cfg))  # fmt: skip
    return path


def test_grid_writes_figures_tables_and_report(tmp_path, intent_checkpoint, agent_checkpoint):
    cfg = comanip.compose([
        "agent=ddqn", "human=parametric", f"intent.checkpoint={intent_checkpoint}",
        f"agent.checkpoint={agent_checkpoint}", "eval.controllers=[fixed_nom,ann,ddqn]",
        "eval.ids=[4,6]", "eval.humans=[parametric,heldout]", "eval.train_seeds=[0,1]",
        "eval.episodes=6", "eval.bootstrap=200", "logger=none",
    ])  # fmt: skip
    rows = run(cfg, tmp_path)
    for human in ("parametric", "heldout"):
        for fig in ("fig4_7_profiles", "fig4_8_costs", "fig5_1_gain"):
            assert (tmp_path / f"{fig}_{human}.png").stat().st_size > 1000
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["rows"] == json.loads(json.dumps(rows))
    # 2 people x 2 ids x (fixed_nom, ann, ddqn pooled, ddqn seed 0, ddqn seed 1)
    assert len(rows) == 20
    with (tmp_path / "metrics.csv").open() as f:
        table = list(csv.DictReader(f))
    assert len(table) == len(rows)
    for r, t in zip(rows, table, strict=True):
        assert t["controller"] == r["controller"] and t["train_seed"] == r["train_seed"]
        for key in ("cost", "effort_scaled", "jerk_scaled", "success_rate"):
            assert float(t[key]) == pytest.approx(r[key], rel=1e-12)
    report = (tmp_path / "report.md").read_text()
    pooled = [r for r in rows if r["controller"] == "ddqn" and r["train_seed"] == "all"]
    assert all(f"{r['cost']:.3g}" in report for r in pooled)
    assert "ANN+DDQN has the lowest total cost" in report
    assert "grows at ID 6" in report
    assert all(p["pairs"] == 12 for p in metrics["paired"])  # 6 episodes x 2 training seeds
    heldout = [r for r in rows if r["human"] == "heldout"]
    assert heldout and all(r["episodes"] in (6, 12) for r in heldout)


def test_bootstrap_interval_covers_the_mean_and_shrinks_with_data():
    rng = np.random.default_rng(0)
    small = rng.normal(1.0, 1.0, 40)
    large = rng.normal(1.0, 1.0, 4000)
    lo_s, hi_s = bootstrap_ci(small, np.zeros(40), 500, 0.95, rng)
    lo_l, hi_l = bootstrap_ci(large, np.zeros(4000), 500, 0.95, rng)
    assert lo_l < 1.0 < hi_l and (hi_l - lo_l) < (hi_s - lo_s) / 5


def test_quick_comparison_has_the_full_comparisons_cells():
    full = comanip.compose(["experiment=thesis_comparison"])
    quick = comanip.compose(["experiment=thesis_comparison_quick"])
    for key in ("controllers", "ids", "humans", "train_seeds"):
        assert list(quick.eval[key]) == list(full.eval[key])
    assert quick.agent.episodes < full.agent.episodes and quick.agent.kind == "ddqn"
