"""The batched TorchRL env: specs, partial resets, recording, episode ends, seeding."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import Compose, ObservationNorm, RewardSum, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs

import comanip

NOMINAL = 2  # index of the multiplier 1.0


def act(td, n):
    return td.set("action", torch.full((n,), NOMINAL))


@pytest.fixture(scope="module")
def cfg():
    return comanip.prepare(comanip.compose(["agent=fixed_nom", "id=4"]))


def test_check_env_specs(cfg):
    check_env_specs(comanip.make_env(cfg, batch_size=4))


def test_check_env_specs_with_transforms(cfg):
    env = TransformedEnv(
        comanip.make_env(cfg, batch_size=4),
        Compose(StepCounter(), RewardSum(), ObservationNorm(loc=0.0, scale=1.0, in_keys=["obs"])),
    )
    check_env_specs(env)


def test_step_runs_decision_ticks(cfg):
    env = comanip.make_env(cfg, batch_size=3)
    td = env.reset()
    td = env.step(act(td, 3))["next"]
    assert torch.all(td["tick"] == cfg.env.decision_ticks)
    assert td["obs"].shape == (3, cfg.env.obs_ticks * 4)
    assert td["reward"].shape == (3, 1) and torch.all(td["reward"] <= 0)
    obs = td["obs"].reshape(3, cfg.env.obs_ticks, 4)
    assert torch.allclose(obs[:, :, 2], torch.ones(3, cfg.env.obs_ticks))  # G_H pinned at nom


def test_partial_reset_honours_mask(cfg):
    env = comanip.make_env(cfg, batch_size=4)
    td = env.reset()
    for _ in range(3):
        td = env.step(act(td, 4))["next"]
    before = env.sim["x"].clone()
    td["_reset"] = torch.tensor([[True], [False], [True], [False]])
    out = env.reset(td)
    assert out["tick"].tolist() == [0, 120, 0, 120]
    assert torch.equal(env.sim["x"][[1, 3]], before[[1, 3]])
    assert torch.all(env.sim["x"][[0, 2]] == 0)


def test_reset_takes_subject_id_and_gain(cfg):
    env = comanip.make_env(cfg, batch_size=3)
    reset = TensorDict(
        {
            "subject": torch.tensor([5, 0, 2]),
            "fitts_id": torch.tensor([4.0, 6.0, 6.0]),
            "G_fixed": torch.tensor([0.33, 2.68, float("nan")]),
        },
        [3],
    )
    td = env.reset(reset)
    info = env.episode_info()
    assert info["subject"].tolist() == [5, 0, 2]
    assert info["W"].tolist() == pytest.approx([0.4 / 15, 0.4 / 63, 0.4 / 63])
    assert td["G_H"].tolist() == pytest.approx([0.33, 2.68, 1.0])
    with pytest.raises(ValueError, match="subject"):
        env.reset(TensorDict({"subject": torch.tensor([6, 0, 0])}, [3]))


def test_episodes_end_and_freeze(cfg):
    env = comanip.make_env(cfg, batch_size=6, record=True)
    td = env.reset()
    for _ in range(env.max_steps):
        td = env.step(act(td, 6))["next"]
        if td["done"].all():
            break
    assert td["done"].all()
    assert torch.equal(td["terminated"].squeeze(-1), td["success"])
    length = env.episode_info()["length"]
    traces = env.trace_arrays()
    for i in range(6):
        assert torch.all(traces["x"][i, length[i] :] == 0)  # nothing recorded after the end
    # a finished episode no longer advances
    tick = td["tick"].clone()
    td = env.step(act(td, 6))["next"]
    assert torch.equal(td["tick"], tick)


def test_recording_is_opt_in(cfg):
    env = comanip.make_env(cfg, batch_size=2)
    with pytest.raises(RuntimeError, match="record"):
        env.trace_arrays()


def _traces(cfg, seed):
    env = comanip.make_env(cfg, batch_size=4, record=True, seed=seed)
    td = env.reset()
    for _ in range(10):
        td = env.step(act(td, 4))["next"]
    return env.trace_arrays()["F_h"]


def test_seeded_generator(cfg):
    a, b, c = _traces(cfg, 0), _traces(cfg, 0), _traces(cfg, 1)
    assert torch.equal(a, b)
    assert not torch.equal(a, c)


def test_recorded_d2t_and_force_consistency(cfg):
    env = comanip.make_env(cfg, batch_size=2, record=True)
    td = env.reset()
    for _ in range(5):
        td = env.step(act(td, 2))["next"]
    tr = env.trace_arrays()
    n = int(env.episode_info()["length"].min())
    assert torch.allclose(tr["d2t"][:, :n], cfg.task.D - tr["x"][:, :n])
    assert torch.all(tr["K_HII"][:, :n] == 0)  # intent=none


def _rewards_to_the_end(*extra):
    """Three fixed-nominal episodes at ID 4 to their ends: the rewards [chunks, 3] and the
    last output."""
    cfg = comanip.compose(["agent=fixed_nom", "id=4", "reward.scalers=none", *extra])
    env = comanip.make_env(cfg, batch_size=3, seed=5)
    td, rewards = env.reset(), []
    while True:
        td = env.step(act(td, 3))["next"]
        rewards.append(td["reward"][:, 0].clone())
        if td["done"].all():
            return torch.stack(rewards), td


def test_time_cost_charges_every_chunk_before_the_end_and_leaves_the_cost_alone():
    run = _rewards_to_the_end
    r0, end0 = run()
    r1, end1 = run("reward.time_cost=0.25")
    counted = end0["episode_chunks"]  # chunks before each episode ended
    alive = torch.arange(len(r0))[:, None] < counted[None, :]
    assert torch.allclose(r1, r0 - 0.25 * alive.float(), atol=1e-6)
    assert torch.equal(end1["episode_cost"], end0["episode_cost"])  # the thesis' cost
    assert torch.allclose(end1["episode_return"], r1.sum(0), atol=1e-4)


def test_running_reward_charges_the_sums_since_the_start():
    """reward.accumulate=running: each chunk's cost is of the effort and jerk accumulated
    since the episode's start (fixed scales here, so the values can be checked by hand)."""

    def run(*extra):
        cfg = comanip.compose(["agent=fixed_nom", "id=4", "reward.scalers=none", "reward.w=0.6",
                               *extra])  # fmt: skip
        env = comanip.make_env(cfg, batch_size=2, seed=5)
        td, out = env.reset(), []
        for _ in range(4):
            td = env.step(act(td, 2))["next"]
            out.append((td["reward"][:, 0].clone(), env.sim["effort"].clone(),
                        env.sim["jerk"].clone()))  # fmt: skip
        return out, cfg

    chunk, _ = run()
    running, cfg = run("reward.accumulate=running")
    for (_, P, J), (r_r, P2, J2) in zip(chunk, running, strict=True):
        assert torch.equal(P, P2) and torch.equal(J, J2)  # the same episodes
        want = -(0.6 * P / cfg.reward.effort_scale + 0.4 * J / cfg.reward.jerk_scale)
        assert torch.allclose(r_r, want, rtol=1e-5)
    (r1, P1, J1), (r2, P2, J2) = chunk[:2]
    # the chunk reading charges only the second chunk's own increments
    want = -(0.6 * (P2 - P1) / cfg.reward.effort_scale + 0.4 * (J2 - J1) / cfg.reward.jerk_scale)
    assert torch.allclose(r2, want, rtol=1e-4, atol=1e-7)


# ------------------------------------------------------------------ as TorchRL users expect
def test_make_env_without_a_batch_size_is_a_single_env_for_torchrls_recipes(intent_checkpoint):
    """batch_size=[]: ObservationNorm.init_stats and a Collector with the sota spec run as
    TorchRL's DQN example writes them."""
    from torchrl.collectors import Collector
    from torchrl.data import Composite
    from torchrl.envs import ObservationNorm, TransformedEnv
    from torchrl.modules import MLP, QValueActor

    cfg = comanip.compose(["agent=ann", "id=4", f"intent.checkpoint={intent_checkpoint}"])
    env = comanip.make_env(cfg, seed=0, prepare=True)
    assert env.batch_size == torch.Size([]) and env.action_spec.shape == torch.Size([])
    check_env_specs(env)
    env = TransformedEnv(env, ObservationNorm(in_keys=["obs"], standard_normal=True))
    env.transform.init_stats(num_iter=30, reduce_dim=0, cat_dim=0)
    assert env.transform.loc.shape == env.observation_spec["obs"].shape
    n_obs = env.observation_spec["obs"].shape[-1]
    mlp = MLP(in_features=n_obs, out_features=env.action_spec.space.n, num_cells=[16])
    actor = QValueActor(mlp, in_keys=["obs"], spec=Composite(action=env.action_spec))
    collector = Collector(env, actor, frames_per_batch=16, total_frames=32)
    batches = [b for b in collector]
    collector.shutdown()
    assert [b.shape for b in batches] == [torch.Size([16])] * 2


def test_copies_draw_distinct_streams_unless_seeded():
    from torchrl.envs import SerialEnv

    cfg = comanip.prepare(comanip.compose(["agent=fixed_nom", "id=4"]))
    force = SerialEnv(2, lambda: comanip.make_env(cfg)).rollout(2)["next", "obs"][..., 1::4]
    assert not torch.equal(force[0], force[1])  # two people, not one twice
    again = SerialEnv(2, lambda: comanip.make_env(cfg))
    again.set_seed(7)
    other = SerialEnv(2, lambda: comanip.make_env(cfg))
    other.set_seed(7)
    a, b = again.rollout(2)["next", "obs"], other.rollout(2)["next", "obs"]
    assert torch.equal(a, b) and not torch.equal(a[0], a[1])  # set_seed: s, s+1 per copy


def test_public_api_signatures_match_the_modules():
    import inspect

    from comanip.agents.policies import make_policy
    from comanip.episodes.env import make_env
    from comanip.sim.plant import make_plant

    for public, module in ((comanip.make_env, make_env), (comanip.make_plant, make_plant),
                           (comanip.make_policy, make_policy)):  # fmt: skip
        mine = inspect.signature(module).parameters
        theirs = inspect.signature(public).parameters
        assert set(mine) <= set(theirs), (public.__name__, set(mine) - set(theirs))
    cfg = comanip.compose([])
    assert comanip.make_plant(cfg, dtype=torch.float64).simulate(
        torch.zeros(1, 5, dtype=torch.float64), 1.0)[0].dtype == torch.float64


def test_unparked_penalty_is_charged_once_when_an_episode_times_out_unparked():
    run = _rewards_to_the_end
    # a time limit too short to park: every episode times out, charged in its last chunk
    r0, end0 = run("task.time_limit=2.5")
    r1, end1 = run("task.time_limit=2.5", "reward.unparked_penalty=0.7")
    assert not end0["success"].any()
    last = torch.arange(len(r0))[:, None] == (end0["episode_chunks"] - 1)[None, :]
    assert torch.allclose(r1, r0 - 0.7 * last.float(), atol=1e-6)
    assert torch.equal(end1["episode_cost"], end0["episode_cost"])  # the thesis' cost
    assert torch.allclose(end1["episode_return"], r1.sum(0), atol=1e-4)
    # episodes that park are never charged
    p0, park = run()
    p1, _ = run("reward.unparked_penalty=0.7")
    assert park["success"].all() and torch.equal(p0, p1)


# --------------------------------------------------------------------------- the compiled tick
def _recorded(cfg, n: int, decisions: int, seed: int = 0) -> dict[str, torch.Tensor]:
    env = comanip.make_env(cfg, batch_size=n, record=True, seed=seed)
    td = env.reset()
    for _ in range(decisions):
        td = env.step(act(td, n))["next"]
    return env.trace_arrays()


def _untrained_person(tmp_path):
    """An untrained C-VAE of the default person's shape (a vector per subject), saved as a
    checkpoint ``human.checkpoint`` can name."""
    from comanip.artifacts.checkpoints import save_checkpoint
    from comanip.humans.cvae import fit_settings
    from tests.test_cvae import SUBJECTS, model

    path = tmp_path / "h.pt"
    save_checkpoint(path, "human", model(identity=True).state_dict(),
                    {"config": fit_settings(comanip.compose(["human=cvae"])),
                     "subjects": SUBJECTS})  # fmt: skip
    return path


def test_episodes_of_one_noise_stream_take_the_same_draws_of_the_person(tmp_path):
    """Common random numbers (the reset input ``noise_stream``): one subject on one stream is
    one episode; its own stream, or another subject on the same draws, is another. A later
    reset without streams gives the started episodes their own; a stream outside the batch is
    refused before anything changes."""
    cfg = comanip.prepare(comanip.compose([
        "human=cvae", f"human.checkpoint={_untrained_person(tmp_path)}", "agent=fixed_nom",
        "intent=none", "id=4"]))  # fmt: skip
    env = comanip.make_env(cfg, batch_size=4, record=True, seed=3)
    td = env.reset(TensorDict({"subject": torch.tensor([0, 0, 0, 1]),
                               "noise_stream": torch.tensor([0, 0, 2, 0])}, [4]))  # fmt: skip
    for _ in range(4):
        td = env.step(act(td, 4))["next"]
    F = env.trace_arrays()["F_h"]
    assert F[0, :160].abs().max() > 0 and torch.equal(F[0], F[1])
    assert not torch.equal(F[0], F[2]) and not torch.equal(F[0], F[3])
    td["_reset"] = torch.tensor([[False], [True], [False], [False]])
    env.reset(td)
    assert env.noise_stream.tolist() == [0, 1, 2, 0]
    ticks = env.sim["tick"].clone()
    with pytest.raises(ValueError, match="noise_stream"):
        env.reset(TensorDict({"noise_stream": torch.tensor([0, 0, 4, 0])}, [4]))
    assert torch.equal(env.sim["tick"], ticks) and env.noise_stream.tolist() == [0, 1, 2, 0]
    # without the input the person draws its own, as before (no streams kept)
    assert comanip.make_env(cfg, batch_size=2, seed=3).noise_stream is None


@pytest.fixture(scope="module")
def compiled_cfg():
    # two ticks a graph: what a longer graph compiles, at a quarter of its compile time
    return comanip.prepare(comanip.compose(["agent=ann", "id=4", "env.compile=true",
                                            "env.compile_ticks=2"]))  # fmt: skip


def test_compiled_tick_is_one_seeded_graph_that_computes_what_the_eager_tick_does(
        compiled_cfg, monkeypatch):  # fmt: skip
    """No graph breaks (the people's draws handed in, no data-dependent branch); a new env
    of the same size compiles nothing; the same seed gives the same episodes; and the eager
    tick handed the same up-front draws (``compiled_ticks`` swapped for the plain function)
    follows the compiled one to float rounding."""
    import torch._dynamo as dynamo

    from comanip.episodes import env as env_module

    compiled = _recorded(compiled_cfg, 64, 5)
    graphs = dynamo.utils.counters["stats"]["unique_graphs"]
    again = _recorded(compiled_cfg, 64, 5)
    assert dynamo.utils.counters["stats"]["unique_graphs"] == graphs
    assert not dynamo.utils.counters["graph_break"]
    assert all(torch.equal(compiled[k], again[k]) for k in compiled)
    assert not torch.equal(compiled["F_h"], _recorded(compiled_cfg, 64, 5, seed=1)["F_h"])
    monkeypatch.setattr(env_module, "compiled_ticks", lambda: env_module.measured_ticks)
    eager = _recorded(compiled_cfg, 64, 5)
    for k in ("x", "v", "F_h", "G_H", "K_HII"):
        torch.testing.assert_close(compiled[k], eager[k], rtol=1e-4, atol=1e-4)


def test_a_compiled_graph_is_the_longest_run_of_ticks_that_divides_a_decision():
    from comanip.episodes.env import graph_ticks

    assert [graph_ticks(40, k) for k in (1, 7, 8, 40, 64)] == [1, 5, 8, 40, 40]
    assert graph_ticks(25, 8) == 5 and graph_ticks(13, 8) == 1


def test_compiled_cvae_tick_is_one_graph_that_follows_the_eager_tick(tmp_path, monkeypatch):
    """The learned person compiled: its encoder's moving columns and the LSTM cell trace
    without a break, and the eager tick handed the same draws (which moves the columns the
    same way) follows the graph to float rounding over several decisions."""
    import torch._dynamo as dynamo

    from comanip.episodes import env as env_module

    cfg = comanip.prepare(comanip.compose([
        "human=cvae", f"human.checkpoint={_untrained_person(tmp_path)}", "agent=ann",
        "intent=none", "env.compile=true", "env.compile_ticks=2"]))  # fmt: skip
    dynamo.utils.counters.clear()
    compiled = _recorded(cfg, 16, 4)
    assert not dynamo.utils.counters["graph_break"]
    monkeypatch.setattr(env_module, "compiled_ticks", lambda: env_module.measured_ticks)
    eager = _recorded(cfg, 16, 4)
    for k in ("x", "v", "F_h", "G_H"):
        torch.testing.assert_close(compiled[k], eager[k], rtol=1e-4, atol=1e-4)
    assert compiled["F_h"][:, :160].abs().max() > 0


@pytest.mark.slow
def test_compiled_tick_draws_other_episodes_of_the_same_distribution():
    """Its random stream differs from the eager tick's (another key), its people do not: the
    means of whole episodes agree within their standard errors."""
    import numpy as np

    from comanip.episodes.rollout import measure, run_episodes

    means = {}
    for on in (False, True):
        c = comanip.prepare(comanip.compose(["agent=ann", "id=6", f"env.compile={on}"]))
        per = measure(c, run_episodes(c, 256, seed=5, batch=256))
        means[on] = {k: np.array([m[k] for m in per]) for k in ("effort", "completion_time")}
    for k in ("effort", "completion_time"):
        a, b = means[False][k], means[True][k]
        se = np.sqrt(a.var(ddof=1) / len(a) + b.var(ddof=1) / len(b))
        assert abs(a.mean() - b.mean()) < 4 * se, (k, a.mean(), b.mean(), se)
        assert not np.array_equal(a, b)
