"""The controller grid: figures exist, tables agree with metrics.json, claims are stated."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch

import comanip
from comanip.agents.policies import fit_obs_norm, make_ddqn_policy, policy_manifest
from comanip.artifacts.checkpoints import save_checkpoint
from comanip.episodes.rollout import Episodes, measure
from comanip.evaluate import run
from comanip.evaluation.claims import CLAIM_COLUMNS, check, growth
from comanip.evaluation.comparison import all_pairs, claims, jerk_share, summary_rows
from comanip.evaluation.statistics import bootstrap_ci, difference, paired_stats
from comanip.reporting.sweep import paired_rows


@pytest.fixture(scope="module")
def agent_checkpoint(tmp_path_factory):
    cfg = comanip.compose(["agent=ddqn", "human=parametric"])
    torch.manual_seed(0)  # the weights too, not only the statistics: the same agent in any order
    policy = make_ddqn_policy(cfg)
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
        for fig in ("fig4_7_profiles", "fig4_8_costs", "fig5_1_gain", "fig_completion"):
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
        for key in ("cost_trial", "cost_chunk", "effort_scaled", "jerk_scaled", "success_rate"):
            assert float(t[key]) == pytest.approx(r[key], rel=1e-12)
    report = (tmp_path / "report.md").read_text()
    pooled = [r for r in rows if r["controller"] == "ddqn" and r["train_seed"] == "all"]
    assert all(f"{r['cost_trial']:.3g}" in report for r in pooled)
    assert "ANN+DDQN has the lowest total cost" in report and "jerk share" in report
    assert "grows at ID 6" in report and "lowers both effort and jerk" in report
    assert all(p["pairs"] == 12 for p in metrics["paired"])  # 6 episodes x 2 training seeds
    assert all(p["seeds"] == 2 and len(p["per_seed"]) == 2 for p in metrics["paired"])
    found = json.loads((tmp_path / "claims.json").read_text())
    assert found and all(list(c) == list(CLAIM_COLUMNS) for c in found)
    assert {c["person"] for c in found} == {"parametric", "heldout"}
    assert (tmp_path / "fig_seeds.png").stat().st_size > 1000
    heldout = [r for r in rows if r["human"] == "heldout"]
    assert heldout and all(r["episodes"] in (6, 12) for r in heldout)
    # what a study's sweep report takes from each grid: one paired row per person and ID
    study = paired_rows(metrics)
    assert {(r["human"], r["id"]) for r in study} == {(h, i) for h in ("parametric", "heldout")
                                                      for i in (4, 6)}  # fmt: skip
    for r in study:
        p = next(q for q in metrics["paired"] if (q["human"], q["id"], q["key"], q["a"], q["b"])
                 == (r["human"], r["id"], "cost_trial", "ddqn", "ann"))  # fmt: skip
        assert r["cost_diff"] == p["mean"] and r["cost_diff_seed_ci95"] == [p["seed_lo"],
                                                                            p["seed_hi"]]
        assert r["seeds"] == 2 and r["verdict"] and 0.0 <= r["success_ddqn"] <= 1.0
        assert r["effort_diff"] is not None and r["jerk_diff"] is not None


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


def _pair(key, mean, lo, hi, seed_lo=float("nan"), seed_hi=float("nan"), seeds=1):
    return {"key": key, "mean": mean, "lo": lo, "hi": hi, "seed_lo": seed_lo,
            "seed_hi": seed_hi, "seeds": seeds, "per_seed": {}, "pairs": 100}  # fmt: skip


def _verdict(found, claim, a, b, measure):
    (row,) = [c for c in found if c["claim"].startswith(claim) and c["controller"] == a
              and c["comparator"] == b and c["measure"] == measure]  # fmt: skip
    return row


def test_a_claim_needs_its_interval_below_zero_and_the_task_completed():
    rates = {("cvae", 6, "ann"): 1.0, ("cvae", 6, "ddqn"): 0.99, ("cvae", 6, "fixed_nom"): 1.0}
    pairs = {
        # seed-level interval below 0: reproduced
        ("cvae", 6, "ddqn", "ann", "cost_trial"): _pair("cost_trial", -0.02, -0.03, -0.01,
                                                         -0.035, -0.005, seeds=5),
        # bootstrap below 0, seed-level across it: the seed level decides
        ("cvae", 6, "ddqn", "fixed_nom", "cost_trial"): _pair("cost_trial", -0.02, -0.03, -0.01,
                                                               -0.05, 0.01, seeds=5),
        # a controller without training seeds: its episodes' bootstrap decides
        ("cvae", 6, "ann", "fixed_nom", "effort"): _pair("effort", -1.0, -1.5, -0.5),
        ("cvae", 6, "ddqn", "ann", "effort"): _pair("effort", 0.3, 0.1, 0.5, 0.0, 0.6, seeds=5),
    }  # fmt: skip
    found = check(rates, pairs)
    assert _verdict(found, "ANN+DDQN has", "ddqn", "ann", "cost_trial")["verdict"] == "reproduced"
    row = _verdict(found, "ANN+DDQN has", "ddqn", "fixed_nom", "cost_trial")
    assert row["verdict"] == "inconclusive" and row["seed_ci95"] == [-0.05, 0.01]
    assert _verdict(found, "adaptive", "ann", "fixed_nom", "effort")["verdict"] == "reproduced"
    row = _verdict(found, "ANN+DDQN lowers both", "ddqn", "ann", "effort")
    assert row["verdict"] == "not reproduced" and "not below 0" in row["reason"]
    assert set(row) >= set(CLAIM_COLUMNS)
    # the same numbers, but the agent parks less: 0.90 (< 0.95), 0.96 (4 points below 1.0)
    for rate, why in ((0.90, "parks in 90% of episodes (< 95%)"), (0.96, "4% below")):
        rates[("cvae", 6, "ddqn")] = rate
        row = _verdict(check(rates, pairs), "ANN+DDQN has", "ddqn", "ann", "cost_trial")
        assert row["verdict"] == "not reproduced: does not complete the task"
        assert why in row["reason"] and not row["reproduced"]
    rates[("cvae", 6, "ddqn")] = 0.985  # 1.5 points below: allowed
    assert _verdict(check(rates, pairs), "ANN+DDQN has", "ddqn", "ann",
                    "cost_trial")["verdict"] == "reproduced"  # fmt: skip


def test_growth_at_id_6_uses_the_seed_level_interval():
    rng = np.random.default_rng(0)
    seeds = np.repeat(np.arange(5), 40)
    d4 = rng.normal(-0.01, 0.01, 200) + np.repeat([0.0, 0.002, -0.002, 0.001, -0.001], 40)
    d6 = d4 - 0.05
    rates = {("cvae", f, c): 1.0 for f in (4, 6) for c in ("ann", "ddqn")}
    line = growth("cvae", {4: (d4, seeds), 6: (d6, seeds)}, rates, 500, 0.95, rng)
    assert line["verdict"] == "reproduced" and line["estimate"] == pytest.approx(-0.05)
    lo, hi = line["seed_ci95"]
    assert lo < -0.05 < hi < 0
    line = growth("cvae", {4: (d4, seeds), 6: (d4 + 0.0001, seeds)}, rates, 500, 0.95, rng)
    assert line["verdict"] == "not reproduced"


def _traces(parks: bool, rng: np.random.Generator, dt: float = 0.008):
    """A hand-made trial at ID 4: a minimum-jerk reach to the target, held there (parks), or
    one that stops 5 cm short and leaves the cart standing until the 15 s limit."""
    D = 0.4
    goal, T = (D, 2.0) if parks else (D - 0.05, 1.6)
    T = T * (1 + 0.05 * rng.standard_normal())
    n_move = int(T / dt)
    s = np.linspace(0, 1, n_move)
    x = goal * (10 * s**3 - 15 * s**4 + 6 * s**5)
    rest = int(2.2 / dt) if parks else int(15.0 / dt) - n_move
    x = np.concatenate([x, np.full(rest, goal)])
    v = np.gradient(x, dt)
    F = 26.0 * np.gradient(v, dt) + 8.0 * v  # mass times acceleration, plus friction
    return {"x": x, "v": v, "F_h": F, "G_H": np.ones_like(x)}


def _episodes(parks: bool, n: int, rng) -> Episodes:
    runs = [_traces(parks, rng) for _ in range(n)]
    width = max(len(r["x"]) for r in runs)
    traces = {k: np.stack([np.pad(r[k], (0, width - len(r[k]))) for r in runs])
              for k in runs[0]}  # fmt: skip
    info = {"length": np.array([len(r["x"]) for r in runs]), "W": np.full(n, 0.4 / 15),
            "subject": np.zeros(n, int), "fitts_id": np.full(n, 4.0)}  # fmt: skip
    return Episodes(traces, info)


def test_an_agent_that_never_parks_is_cheaper_by_cost_chunk_and_its_claim_is_not_reproduced():
    cfg = comanip.compose(["human=parametric", "id=4", "reward.scalers=none"])
    rng = np.random.default_rng(1)
    episodes = []
    for controller, parks, seeds in (("ann", True, [-1]), ("ddqn", False, range(5))):
        for s in seeds:
            per = measure(cfg, _episodes(parks, 8, rng))
            for i, m in enumerate(per):
                m.update(controller=controller, human="cvae", id=4, fault_level=0.0,
                         train_seed=s, episode=i)  # fmt: skip
            episodes += per
    ann = [e for e in episodes if e["controller"] == "ann"]
    ddqn = [e for e in episodes if e["controller"] == "ddqn"]
    assert all(e["success"] == 1.0 for e in ann) and all(e["success"] == 0.0 for e in ddqn)
    assert all(e["completion_time"] == 15.0 for e in ddqn)  # counted at the limit
    rows = summary_rows(episodes, 200, 0.95, 0)
    pairs = all_pairs(episodes, 200, 0.95, 0)
    chunk = pairs[("cvae", 4, 0.0, "ddqn", "ann", "cost_chunk")]
    assert chunk["seed_hi"] < 0  # the standing cart's free chunks make it "cheaper"
    found = claims(rows, pairs, episodes, 200, 0.95, 0)
    row = _verdict(found, "ANN+DDQN has", "ddqn", "ann", "cost_trial")
    assert row["verdict"] == "not reproduced: does not complete the task"
    assert row["reason"].startswith("parks in 0% of episodes") and row["success"] == 0.0


def test_jerk_share_is_the_fraction_of_the_cost_that_is_jerk():
    row = {"effort_scaled": 0.2, "jerk_scaled": 0.8, "cost_trial": 0.65 * 0.2 + 0.35 * 0.8}
    assert jerk_share(row) == pytest.approx(0.35 * 0.8 / row["cost_trial"])


def test_a_single_run_against_the_seeded_agent_is_paired_seed_by_seed():
    fixed = [{"train_seed": -1, "episode": i, "jerk": 1.0 + i} for i in range(3)]
    agent = [{"train_seed": s, "episode": i, "jerk": 2.0 + i + s} for s in range(4)
             for i in range(3)]  # fmt: skip
    diffs, seeds = difference(fixed, agent, "jerk")
    assert sorted(set(seeds.tolist())) == [0, 1, 2, 3]
    assert diffs.tolist() == [-(1.0 + s) for s in range(4) for _ in range(3)]
    p = paired_stats(fixed, agent, "jerk", 100, 0.95, np.random.default_rng(0))
    assert p["seeds"] == 4 and p["seed_hi"] < 0 and p["per_seed"]["3"] == -4.0


def test_learning_curves_put_the_seeds_on_common_episode_counts(tmp_path):
    from comanip.reporting.comparison import fig_learning
    from comanip.reporting.figures import labels_of

    def curve(shift):
        return [{"episodes_trained": 1000 * k + shift, "cost_trial": 0.5 - 0.01 * k,
                 "success": 1.0} for k in range(1, 8)]  # fmt: skip

    seeds = [{"id": 6, "seed": s, "curve": curve(37 * s), "best": curve(37 * s)[-1]}
             for s in range(3)]  # fmt: skip
    path = fig_learning(seeds, tmp_path / "curves.png")
    axes = labels_of(path)
    assert [a["title"] for a in axes] == ["ID 6: validation cost_trial", "ID 6: validation success"]
    assert all(a["xlabel"] == "training episodes" for a in axes)


@pytest.mark.slow  # ~85 s: two interpreter start-ups and three trainings
def test_missing_agents_train_side_by_side_into_the_cache(tmp_path, intent_checkpoint,
                                                         human_checkpoint):  # fmt: skip
    """eval.train_jobs=2: the grid's two missing agents are trained in two spawned processes
    (one torch thread each) into the cache, and are the same artifacts (same parameters) as
    the one trained in this process, one after another."""
    from comanip.artifacts.checkpoints import load_checkpoint

    def grid_run(cache, jobs, seeds):
        cfg = comanip.compose([
            "agent=ddqn", "human=cvae", "id=4", f"intent.checkpoint={intent_checkpoint}",
            f"human.checkpoint={human_checkpoint}", "agent.checkpoint=auto",
            "reward.scalers=none", "agent.envs=4", "agent.batch_size=32", "agent.memory=2000",
            "agent.hidden=[16,16]", "agent.updates_per_batch=4", "agent.warmup_frames=64",
            "agent.episodes=8", "train.eval_episodes=4", "train.final_eval_episodes=4",
            "eval.controllers=[ann,ddqn]", "eval.ids=[4]", "eval.humans=[cvae,heldout]",
            f"eval.train_seeds={seeds}", "eval.episodes=4", "eval.bootstrap=100",
            f"eval.train_jobs={jobs}", f"paths.cache={cache}", "logger=none",
        ])  # fmt: skip
        run(cfg, tmp_path / f"run-{jobs}")
        return sorted((cache / "agents").glob("ddqn-*/checkpoints/final.pt"))

    side_by_side = grid_run(tmp_path / "a", 2, "[0,1]")
    assert len(side_by_side) == 2  # one agent per training seed, whichever person a cell has
    (alone,) = grid_run(tmp_path / "b", 1, "[0]")
    same = [p for p in side_by_side if p.parent.parent.name == alone.parent.parent.name]
    assert len(same) == 1  # the same key: the same setup
    sa, sb = (load_checkpoint(p, "agent")[0] for p in (same[0], alone))
    weights = [k for k in sa if k.startswith("policy/")]
    assert all(torch.equal(sa[k], sb[k]) for k in weights)


def test_a_training_worker_ends_with_its_parent(tmp_path):
    """A parent killed outright (SIGKILL: no handler runs) takes its training workers along."""
    import os
    import signal
    import subprocess
    import sys
    import time

    script = tmp_path / "parent.py"
    script.write_text(
        "import multiprocessing, os, time\n"
        "from concurrent.futures import ProcessPoolExecutor\n"
        "from comanip.evaluation.comparison import _worker\n"
        "if __name__ == '__main__':\n"
        "    ctx = multiprocessing.get_context('spawn')\n"
        "    pool = ProcessPoolExecutor(1, mp_context=ctx, initializer=_worker, initargs=(1,))\n"
        "    print(pool.submit(os.getpid).result(), flush=True)\n"
        "    pool.submit(time.sleep, 120)\n"
        "    time.sleep(120)\n"
    )
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    worker = int(parent.stdout.readline())
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait()
    for _ in range(100):
        try:
            state = Path(f"/proc/{worker}/stat").read_text().split(")")[-1].split()[0]
        except FileNotFoundError:
            return
        if state in ("Z", "X"):  # ended, waiting to be reaped by whoever adopted it
            return
        time.sleep(0.1)
    os.kill(worker, signal.SIGKILL)
    raise AssertionError("the worker outlived its parent")


def test_each_grid_person_is_whom_it_names(intent_checkpoint, human_checkpoint):
    from comanip.evaluation.comparison import cell_config, training_config

    cfg = comanip.compose(["agent=ddqn", f"intent.checkpoint={intent_checkpoint}"])
    arts = {"pareto": "none", "intent": str(intent_checkpoint), "human": str(human_checkpoint)}
    seed, f = int(cfg.panel.seed), cfg.fidelity
    people = {name: cell_config(cfg, arts, "ann", name, 4, 0.0, 0)
              for name in ("cvae", "population", "parametric", "heldout", "validation")}
    assert {n: c.human.kind for n, c in people.items()} == {
        "cvae": "cvae", "population": "population", "parametric": "parametric",
        "heldout": "parametric", "validation": "parametric"}  # fmt: skip
    assert {n: int(c.panel.seed) for n, c in people.items()} == {
        "cvae": seed, "population": seed, "parametric": seed,
        "heldout": seed + int(f.heldout_offset),
        "validation": seed + int(cfg.train.validation_offset)}  # fmt: skip
    assert people["population"].human.checkpoint == str(human_checkpoint)
    for person in ("cvae", "population", "parametric"):  # whom the grid's agents train with
        grid = comanip.compose(["agent=ddqn", f"eval.train_human={person}"])
        trains = training_config(grid, arts, 6, 3)
        assert trains.human.kind == person and int(trains.seed) == 3
        assert int(trains.panel.seed) == seed  # validation people come from the training panel
