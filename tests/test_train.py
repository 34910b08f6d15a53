"""The DDQN trainer: a tiny real training run, its outputs, evaluation of the result, resume."""

from __future__ import annotations

import json

import pytest
import torch
from tensordict import TensorDict

import comanip
from comanip.agents.policies import PRECISIONS, make_policy
from comanip.artifacts.checkpoints import CheckpointError, load_checkpoint
from comanip.config import ConfigError
from comanip.sim.observation import obs_size
from comanip.stages.train import (
    Counters,
    Selection,
    crossed,
    epsilon,
    gradient_steps,
    make_buffer,
    make_parts,
    rank,
    validation_config,
)
from comanip.train import run

TINY = [
    "agent=ddqn", "human=parametric", "id=4", "agent.envs=4", "agent.batch_size=32",
    "agent.memory=2000", "agent.hidden=[16,16]", "agent.updates_per_batch=4",
    "agent.warmup_frames=64", "agent.target_sync_episodes=3", "train.eval_episodes=4",
    "train.final_eval_episodes=4", "train.progress=false", "logger=csv",
]  # fmt: skip


@pytest.fixture
def tiny(intent_checkpoint):
    def _cfg(*overrides):
        return comanip.compose([*TINY, f"intent.checkpoint={intent_checkpoint}", *overrides])

    return _cfg


def test_tiny_training_run_writes_everything_and_evaluates(tiny, tmp_path):
    cfg = tiny("agent.episodes=30", "train.eval_every=5", "train.checkpoint_every=1")
    result = run(cfg, tmp_path)
    assert result["episodes"] >= 30 and result["updates"] > 0
    metrics = json.loads((tmp_path / "train_metrics.json").read_text())
    assert metrics["episodes"] == result["episodes"]
    final = metrics["final_eval"]
    assert final["ddqn"]["episodes"] == final["ann"]["episodes"] == 4
    assert 0.0 <= final["ddqn"]["cost_trial"] <= 1.0
    logs = tmp_path / "logs"
    for name in ("train/loss", "train/epsilon", "train/episode_return", "train/q_value",
                 "train/ticks_per_second", "eval/cost_trial", "eval/success"):  # fmt: skip
        assert list(logs.rglob(f"{name}.csv")), name
    # validation during training (every 5 episodes, and the final policy): best.pt is the best
    sel = metrics["selection"]
    curve = sel["curve"]
    assert len(curve) == result["batches"] >= 2  # each batch finishes more than 5 episodes
    assert curve[-1]["episodes_trained"] == result["episodes"]
    assert sel["best"] == min(curve, key=lambda r: rank(r, cfg.train.min_success))
    _, best = load_checkpoint(tmp_path / "checkpoints" / "best.pt", "agent")
    assert best["selected"] == sel["best"]
    assert len((tmp_path / "validation.csv").read_text().splitlines()) == len(curve) + 1
    state, manifest = load_checkpoint(tmp_path / "checkpoints" / "final.pt", "agent")
    assert manifest["config"]["hidden"] == [16, 16] and "optimizer" in state
    # the target network reads observations through the same fitted normalizer
    assert torch.equal(state["target/module/0/loc"], state["policy/module.0.loc"])
    assert torch.equal(state["target/module/0/scale"], state["policy/module.0.scale"])
    assert not torch.all(state["policy/module.0.scale"] == 1.0)
    # the trained agent evaluates through the one evaluator
    from comanip.evaluate import run as evaluate

    ev = tiny(f"agent.checkpoint={tmp_path / 'checkpoints' / 'final.pt'}", "eval.episodes=4")
    rows = evaluate(ev, tmp_path / "eval")
    assert rows[0]["controller"] == "ddqn" and rows[0]["episodes"] == 4


def test_resume_gives_the_same_parameters_as_one_run(tiny, tmp_path):
    first = run(tiny("agent.episodes=1", "train.eval_every=0"), tmp_path / "a")
    assert first["batches"] == 1
    resumed = run(tiny("agent.episodes=20", "train.eval_every=0",
                       f"train.resume={tmp_path / 'a' / 'checkpoints' / 'final.pt'}"),
                  tmp_path / "b")  # fmt: skip
    whole = run(tiny("agent.episodes=20", "train.eval_every=0"), tmp_path / "c")
    assert resumed["episodes"] == whole["episodes"] and whole["batches"] >= 2
    sb, _ = load_checkpoint(tmp_path / "b" / "checkpoints" / "final.pt", "agent")
    sc, _ = load_checkpoint(tmp_path / "c" / "checkpoints" / "final.pt", "agent")
    weights = [k for k in sc if k.startswith(("policy/", "target/"))]
    assert weights and all(torch.equal(sb[k], sc[k]) for k in weights)
    assert sb["counters"] == sc["counters"]


@pytest.mark.parametrize("precision", PRECISIONS)
def test_same_seed_trains_the_same_parameters_another_seed_differs(tiny, tmp_path, precision):
    # another seed differing is a property of the seeding, not of the precision: once, in fp32
    runs = (("a", 0), ("b", 0), ("c", 1)) if precision == "fp32" else (("a", 0), ("b", 0))
    for name, seed in runs:
        run(tiny("agent.episodes=10", "train.eval_every=0", f"seed={seed}",
                 f"agent.precision={precision}"), tmp_path / name)  # fmt: skip
    states = {n: load_checkpoint(tmp_path / n / "checkpoints" / "final.pt", "agent")[0]
              for n, _ in runs}  # fmt: skip
    sa, sb = states["a"], states["b"]
    weights = [k for k in sa if k.startswith("policy/")]
    assert weights and all(torch.equal(sa[k], sb[k]) for k in weights)
    if "c" in states:
        assert any(not torch.equal(sa[k], states["c"][k]) for k in weights)
    ma, mb = (json.loads((tmp_path / n / "train_metrics.json").read_text()) for n in "ab")
    assert ma["final_eval"] == mb["final_eval"]


@pytest.mark.slow
def test_same_seed_trains_the_same_parameters_with_a_compiled_tick(tiny, tmp_path):
    """Determinism on the compiled path too (``env.compile``: its own random stream, so its
    agents differ from the eager path's, and are keyed apart)."""
    for name in ("a", "b", "eager"):
        run(tiny("agent.episodes=10", "train.eval_every=0", "seed=0",
                 f"env.compile={name != 'eager'}"), tmp_path / name)  # fmt: skip
    states = {n: load_checkpoint(tmp_path / n / "checkpoints" / "final.pt", "agent")[0]
              for n in ("a", "b", "eager")}  # fmt: skip
    weights = [k for k in states["a"] if k.startswith("policy/")]
    assert all(torch.equal(states["a"][k], states["b"][k]) for k in weights)
    assert any(not torch.equal(states["a"][k], states["eager"][k]) for k in weights)


def test_selection_prefers_a_policy_that_parks_then_the_lowest_cost():
    parks = {"success": 0.96, "cost_trial": 0.30}
    cheaper = {"success": 0.90, "cost_trial": 0.10}
    best = Selection(curve=[])
    assert best.offer(cheaper, 0.95) and best.offer(parks, 0.95)  # parking wins over cost
    assert not best.offer({"success": 0.93, "cost_trial": 0.05}, 0.95)
    assert best.offer({"success": 1.0, "cost_trial": 0.29}, 0.95)
    assert len(best.curve) == 4 and best.best["cost_trial"] == 0.29
    # if nothing parks often enough: the highest success, then the lowest cost
    none = Selection(curve=[])
    for r in (cheaper, {"success": 0.90, "cost_trial": 0.08}, {"success": 0.5, "cost_trial": 0.0}):
        none.offer(r, 0.95)
    assert none.best == {"success": 0.90, "cost_trial": 0.08}


def test_validation_is_on_people_that_neither_train_nor_test(tiny):
    assert [crossed(1000, a, b) for a, b in ((0, 999), (999, 1000), (1500, 3100))] == [
        False, True, True]  # fmt: skip
    assert not crossed(0, 0, 5000)
    cfg = comanip.compose(["human=cvae", "panel.seed=3"])
    val = validation_config(cfg)
    assert val.human.kind == "parametric" and val.panel.seed == 3 + cfg.train.validation_offset
    assert val.panel.seed not in (3, 3 + cfg.fidelity.heldout_offset)
    same = validation_config(comanip.compose(["human=cvae", "train.validation=train"]))
    assert same.human.kind == "cvae" and same.panel.seed == 0
    with pytest.raises(ConfigError, match="held-out test panel"):
        run(tiny("train.validation_offset=100"), "unused")


def test_agent_auto_takes_the_selected_or_the_final_policy(tiny):
    from comanip.stages.resolve import prepare, resolve_agent_checkpoint

    cfg = prepare(tiny("agent.episodes=8", "agent.checkpoint=auto", "seed=7"), skip=("agent",))
    best = resolve_agent_checkpoint(cfg, say=lambda _: None)
    final = resolve_agent_checkpoint(derive_select(cfg, "final"), say=lambda _: None)
    assert best.name == "best.pt" and final == best.with_name("final.pt")
    assert best.is_file() and final.is_file()
    policy = make_policy(derive_select(cfg, "best", str(best)))
    assert policy is not None


def derive_select(cfg, select, checkpoint="auto"):
    out = cfg.copy()
    out.agent.select, out.agent.checkpoint = select, checkpoint
    return out


def test_epsilon_decays_per_episode_to_its_floor(tiny):
    cfg = tiny()
    assert epsilon(cfg, 0) == 1.0
    assert epsilon(cfg, 1) == pytest.approx(0.92)
    assert epsilon(cfg, 10) == pytest.approx(0.92**10)
    assert epsilon(cfg, 1000) == 0.1


def test_resume_of_another_shape_is_refused(tiny, tmp_path):
    run(tiny("agent.episodes=1", "train.eval_every=0"), tmp_path / "a")
    ckpt = tmp_path / "a" / "checkpoints" / "final.pt"
    with pytest.raises(CheckpointError, match="another agent"):
        run(tiny("agent.hidden=[8]", f"train.resume={ckpt}"), tmp_path / "b")
    assert not (tmp_path / "b" / "train_metrics.json").exists()


def test_evaluating_ddqn_needs_a_checkpoint(tiny):
    with pytest.raises(CheckpointError, match="agent.checkpoint"):
        make_policy(tiny())


def test_short_batches_that_would_cut_episodes_are_refused(tiny, tmp_path):
    with pytest.raises(ConfigError, match="steps_per_batch"):
        run(tiny("agent.steps_per_batch=3"), tmp_path)


def test_train_needs_the_learning_agent(tmp_path):
    with pytest.raises(ConfigError, match="agent"):
        run(comanip.compose(["agent=ann", "intent=none"]), tmp_path)


# ------------------------------------------------------------------ honest budgets
def test_a_budget_that_allows_no_update_is_refused_before_any_work():
    from comanip.stages.train import check_budget

    cfg = comanip.compose(["agent=ddqn", "agent.episodes=8", "agent.envs=4"])
    with pytest.raises(ConfigError, match=r"^agent.warmup_frames: 8 episodes give at most"):
        check_budget(cfg)
    with pytest.raises(ConfigError, match=r"^agent.updates_per_batch: is 0"):
        check_budget(comanip.compose(["agent=ddqn", "agent.updates_per_batch=0"]))
    check_budget(comanip.compose(["agent=ddqn", "agent.episodes=8", "agent.envs=4",
                                  "agent.warmup_frames=16", "agent.batch_size=16"]))  # fmt: skip


def test_an_agent_used_at_another_id_or_person_is_said_with_both(caplog):
    from omegaconf import OmegaConf

    from comanip.agents.policies import warn_if_elsewhere

    trained = comanip.compose(["agent=ddqn", "id=6"])
    manifest = {"config_yaml": OmegaConf.to_yaml(trained)}
    warn_if_elsewhere(manifest, comanip.compose(["agent=ddqn", "id=6"]), "a.pt")
    assert not caplog.records
    warn_if_elsewhere(manifest, comanip.compose(["agent=ddqn", "id=4", "human=parametric"]),
                      "a.pt")  # fmt: skip
    (record,) = caplog.records
    assert record.levelname == "WARNING"
    assert "trained at id=6, human=cvae; used here at id=4, human=parametric" in record.message


def _filled_buffer(cfg, transitions: int = 256):
    n_obs, gen = obs_size(cfg), torch.Generator().manual_seed(0)
    batch = TensorDict({
        "obs": torch.randn(transitions, n_obs, generator=gen),
        "action": torch.randint(len(cfg.env.multipliers), (transitions,), generator=gen),
        "next": {"obs": torch.randn(transitions, n_obs, generator=gen),
                 "reward": -torch.rand(transitions, 1, generator=gen),
                 "done": torch.zeros(transitions, 1, dtype=torch.bool),
                 "terminated": torch.zeros(transitions, 1, dtype=torch.bool)},
    }, batch_size=[transitions])  # fmt: skip
    buffer = make_buffer(cfg)
    buffer.extend(batch)
    return buffer


def test_a_batchs_target_syncs_are_spread_over_its_updates(tiny):
    """10 finished episodes, 4 updates: the target steps after updates 1-4 are 2, 3, 2, 3
    (as if episodes and updates alternated), not 10 before the first update."""
    cfg = tiny("agent.updates_per_batch=4", "agent.warmup_frames=0")
    policy, _, loss, _, optim = make_parts(cfg, None)
    counters = Counters()
    steps: list[int] = []

    class Target:  # records after which update each step comes
        def step(self):
            steps.append(counters.updates)

    gradient_steps(cfg, policy, loss, optim, _filled_buffer(cfg), counters, (Target(), 10))
    assert [steps.count(u) for u in range(4)] == [2, 3, 2, 3]


def test_bf16_updates_track_fp32_ones(tiny):
    """The same buffer and samples: bf16's first losses within 2 % of fp32's (only the
    matmuls' rounding differs), its Q values after 20 updates (lr 0.01: the paths drift
    apart) within 10 % (the master weights, loss and optimizer are fp32 in both)."""
    got = {}
    for precision in PRECISIONS:
        cfg = tiny("agent.updates_per_batch=20", "agent.warmup_frames=0",
                   f"agent.precision={precision}", "agent.hidden=[64,64]")  # fmt: skip
        torch.manual_seed(0)
        policy, _, loss, target, optim = make_parts(cfg, None)
        buffer = _filled_buffer(cfg)
        torch.manual_seed(1)  # the same samples
        got[precision] = gradient_steps(cfg, policy, loss, optim, buffer, Counters(), (target, 0))
    (l32, q32), (l16, q16) = got["fp32"], got["bf16"]
    assert l32 != l16  # bf16 ran
    assert all(abs(a - b) <= 0.02 * abs(a) for a, b in zip(l32[:5], l16[:5], strict=True))
    assert abs(q32[0] - q16[0]) <= 0.10 * abs(q32[0])


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the refusal without a GPU")
def test_a_cuda_device_without_a_gpu_is_refused_naming_the_key(tiny, tmp_path):
    with pytest.raises(ConfigError, match="agent.device.*no CUDA device"):
        run(tiny("agent.device=cuda", "agent.episodes=4"), tmp_path)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_training_on_cuda_runs_and_evaluates_on_the_cpu(tiny, tmp_path):
    result = run(tiny("agent.device=cuda", "agent.episodes=10", "train.eval_every=1"), tmp_path)
    assert result["updates"] > 0
    state, _ = load_checkpoint(tmp_path / "checkpoints" / "final.pt", "agent")
    assert all(v.device.type == "cpu" for k, v in state.items() if k.startswith("policy/"))
