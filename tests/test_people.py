"""The synthetic subject panel and the parametric person."""

from __future__ import annotations

import torch

import comanip
from comanip.config import PanelConfig
from comanip.humans.parametric import Panel, min_jerk


def test_panel_is_drawn_from_seed_within_ranges():
    a, b, c = Panel(PanelConfig(seed=0)), Panel(PanelConfig(seed=0)), Panel(PanelConfig(seed=1))
    assert torch.equal(a.table, b.table)
    assert not torch.equal(a.table, c.table)
    assert a.table.shape == (6, len(a.names))
    cfg = PanelConfig()
    for i, name in enumerate(a.names):
        lo, hi = getattr(cfg, name)
        assert torch.all(a.table[:, i] >= lo - 1e-6) and torch.all(a.table[:, i] <= hi + 1e-6)


def test_min_jerk_profile():
    s = torch.linspace(0, 1, 101)
    pos, vel, acc = min_jerk(s)
    assert pos[0] == 0 and torch.isclose(pos[-1], torch.tensor(1.0))
    assert torch.isclose(vel.max(), torch.tensor(1.875))
    assert vel[0] == 0 and abs(vel[-1]) < 1e-5
    assert torch.all(min_jerk(torch.tensor([1.5]))[0] == 1.0)  # holds at the end


def _force_at_start(gain: str) -> torch.Tensor:
    """Mean F_h over the first half second with every subject, at a fixed gain."""
    cfg = comanip.prepare(comanip.compose([f"agent=fixed_{gain}", "id=4"]))
    env = comanip.make_env(cfg, batch_size=6, seed=0)
    from tensordict import TensorDict

    from comanip.agents.policies import make_policy, reset_inputs

    start = {"subject": torch.arange(6), **reset_inputs(make_policy(cfg), 6)}  # pins G_H
    td = env.reset(TensorDict(start, [6]))
    forces = []
    for _ in range(2):
        td = env.step(td.set("action", torch.full((6,), 2)))["next"]
        forces.append(td["obs"].reshape(6, -1, 4)[:, :, 1])
    return torch.cat(forces, 1).abs().mean()


def test_person_pushes_less_when_the_robot_helps_more():
    f_min, f_nom, f_max = (_force_at_start(g) for g in ("min", "nom", "max"))
    assert f_min > f_nom > f_max > 0


def test_force_limit_is_respected():
    cfg = comanip.prepare(comanip.compose(["agent=fixed_min", "panel.force_limit=[30,30]"]))
    env = comanip.make_env(cfg, batch_size=6, record=True)
    td = env.reset()
    for _ in range(20):
        td = env.step(td.set("action", torch.full((6,), 2)))["next"]
    assert env.trace_arrays()["F_h"].abs().max() <= 30.0 + 1e-4


def test_both_person_models_implement_the_declared_interface(human_checkpoint):
    from comanip.humans.base import Person

    for overrides in (["human=parametric"], ["human=cvae", f"human.checkpoint={human_checkpoint}"]):
        env = comanip.make_env(comanip.compose([*overrides, "reward.scalers=none"]), batch_size=2)
        assert isinstance(env.human, Person)
        # the panel's six people; the learned person's 50 new people (subject identity)
        assert env.human.n_subjects == (6 if overrides[0] == "human=parametric" else 50)
        td = env.reset()
        assert (env.sim["subject"] < env.human.n_subjects).all() and td["obs"].shape[0] == 2


def test_draws_handed_in_are_the_draws_it_would_make():
    """The parametric person with its tick's draws given (``noise``, a compiled tick) pushes
    exactly as with the same numbers drawn from a generator, with and without a corrective
    sub-movement starting (the aim's draw comes first, then the motor noise's)."""
    from tensordict import TensorDict

    from comanip.humans.base import make_human

    cfg = comanip.compose([])
    person = make_human(cfg, float(cfg.plant.dt))
    n, D = 6, float(cfg.task.D)
    for redo in (False, True):
        state = person.initial_state(n)
        person.reset(state, torch.ones(n, dtype=torch.bool), torch.arange(n), torch.full((n,), 6.0),
                     torch.ones(n), torch.Generator().manual_seed(0), torch.zeros(n))  # fmt: skip
        x = torch.full((n,), 0.6 * D)
        if redo:  # the plan over long ago, the cart seen still outside the zone
            state["plan_s"], state["plan_idle"] = torch.ones(n), torch.ones(n)
            state["hist_x"] = x[:, None].expand(n, person.hist_len).clone()
        sim = TensorDict({"x": x, "v": torch.zeros(n), "G_H": torch.ones(n),
                          "tick": torch.full((n,), 50, dtype=torch.long)}, batch_size=[n])
        given = sim.clone().set("human", state.clone())
        sim["human"] = state
        F = person(sim, gen=torch.Generator().manual_seed(3))["F_h"]
        g = torch.Generator().manual_seed(3)
        aim = torch.randn(n, generator=g) if redo else torch.zeros(n)
        white = torch.randn(2, n, generator=g)
        F_given = person(given, noise=torch.cat((white, aim[None])))["F_h"]
        assert torch.equal(F, F_given)
        assert torch.equal(given["human", "plan_dx"], sim["human", "plan_dx"])
        assert bool((sim["human", "plan_s"] == 0).all()) == redo  # a correction did start
