"""The controller grid: figures exist, tables agree with metrics.json, claims are stated."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch

import comanip
from comanip.agents.policies import fit_obs_norm, make_ddqn_policy, policy_manifest
from comanip.artifacts.checkpoints import save_checkpoint
from comanip.evaluate import run
from comanip.evaluation.comparison import bootstrap_ci, claims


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


def _row(controller, fid, cost, effort, jerk, half=0.01):
    r = {"controller": controller, "human": "cvae", "id": fid, "fault_level": 0.0,
         "train_seed": "all" if controller == "ddqn" else ""}  # fmt: skip
    for k, v in (("cost", cost), ("effort", effort), ("jerk", jerk)):
        r.update({k: v, f"{k}_lo": v - half * v, f"{k}_hi": v + half * v})
    return r


def _pair(fid, mean, half):
    return {"human": "cvae", "id": fid, "fault_level": 0.0, "a": "ddqn", "b": "ann", "pairs": 50,
            "key": "cost", "mean": mean, "lo": mean - half, "hi": mean + half}  # fmt: skip


def test_claims_need_separated_intervals_to_count_as_reproduced():
    rows = [_row("fixed_min", 4, 0.30, 20.0, 1.0), _row("fixed_nom", 4, 0.25, 10.0, 2.0),
            _row("fixed_max", 4, 0.28, 5.0, 8.0), _row("ann", 4, 0.20, 6.0, 4.0),
            _row("ddqn", 4, 0.18, 5.5, 3.0)]  # fmt: skip
    rows += [dict(r, id=6) for r in rows]
    rows[-1] = _row("ddqn", 6, 0.15, 5.0, 3.0)
    verdicts = {(c["id"], c["claim"].split()[0]): c["verdict"]
                for c in claims(rows, [_pair(4, -0.02, 0.005), _pair(6, -0.05, 0.03)])}  # fmt: skip
    assert verdicts[(4, "ANN+DDQN")] == "reproduced"
    # fixed_max needs less effort than both adaptive controllers
    assert verdicts[(4, "adaptive")] == "not reproduced"
    assert verdicts[(4, "fixed")] == "reproduced"
    # -0.05 vs -0.02, but the ID 6 interval [-0.08, -0.02] overlaps ID 4's [-0.025, -0.015]
    assert verdicts[("4 vs 6", "the")] == "inconclusive"
    tied = claims(rows, [_pair(4, -0.01, 0.03), _pair(6, -0.05, 0.001)])
    found = {(c["id"], c["claim"].split()[0]): c for c in tied}
    assert found[(4, "ANN+DDQN")]["verdict"] == "inconclusive"  # the paired interval spans 0
    assert not found[(4, "ANN+DDQN")]["reproduced"]
    assert found[("4 vs 6", "the")]["verdict"] == "reproduced"


def test_lowest_cost_claim_says_when_the_agent_parks_less():
    rows = [_row("fixed_nom", 6, 0.25, 10.0, 2.0), _row("ann", 6, 0.20, 6.0, 4.0),
            _row("ddqn", 6, 0.10, 5.5, 3.0)]  # fmt: skip
    for r, rate in zip(rows, (1.0, 1.0, 0.3), strict=True):
        r.update(success_rate=rate, success_rate_lo=rate - 0.05, success_rate_hi=rate + 0.05)
    (line,) = [c for c in claims(rows, [_pair(6, -0.1, 0.01)]) if c["claim"].startswith("ANN")]
    assert line["verdict"] == "reproduced" and "parks in 30% of episodes" in line["detail"]
    rows[2].update(success_rate=0.97, success_rate_lo=0.92, success_rate_hi=1.0)
    (line,) = [c for c in claims(rows, [_pair(6, -0.1, 0.01)]) if c["claim"].startswith("ANN")]
    assert "parks" not in line["detail"]  # 3 points below the others: nothing to say
