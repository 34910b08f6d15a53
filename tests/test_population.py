"""The population person: each episode the learned person or one of the panel's people."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict

import comanip
from comanip.config import ConfigError, validate
from comanip.humans.base import make_human
from comanip.humans.cvae import cache_path, fit_settings, learned
from comanip.humans.population import PopulationHuman


def population_cfg(human_checkpoint, *extra):
    return comanip.compose(["human=population", f"human.checkpoint={human_checkpoint}", *extra])


def test_population_is_a_person_built_on_the_learned_one(human_checkpoint, intent_checkpoint):
    estimator = f"intent.checkpoint={intent_checkpoint}"  # its adaptive trials' gains: keyed
    cfg = population_cfg(human_checkpoint, estimator)
    person = make_human(cfg, float(cfg.plant.dt))
    assert isinstance(person, PopulationHuman) and learned(cfg)
    # the learned member's 50 people and the panel's 6, each an equal share of the subjects
    assert person.n_subjects == math.lcm(int(cfg.human.people), int(cfg.panel.n_subjects)) == 150
    # its learned member is the C-VAE that human=cvae fits: the same cache entry, no refit
    alone = comanip.compose(["human=cvae", estimator])
    assert fit_settings(cfg) == fit_settings(alone)
    assert cache_path(cfg, "data") == cache_path(alone, "data")


def test_each_episode_follows_the_member_it_drew(human_checkpoint):
    cfg = population_cfg(human_checkpoint, "human.cvae_weight=0.3")
    person = make_human(cfg, float(cfg.plant.dt))
    n = 2000
    state = person.initial_state(n)
    mask = torch.ones(n, dtype=torch.bool)
    person.reset(state, mask, torch.arange(n) % person.n_subjects, torch.full((n,), 6.0),
                 torch.ones(n), torch.Generator().manual_seed(1), torch.zeros(n))  # fmt: skip
    share = float((state["member"] == 0).float().mean())
    assert abs(share - 0.3) < 4 * (0.3 * 0.7 / n) ** 0.5  # binomial, 4 sd
    sim = TensorDict({"x": torch.rand(n) * 0.2, "v": torch.rand(n) * 0.1, "G_H": torch.ones(n),
                      "F_h": torch.zeros(n), "tick": torch.full((n,), 3, dtype=torch.long)},
                     batch_size=[n])  # fmt: skip
    members = state.clone()
    sim["human"] = state
    F = person(sim, gen=torch.Generator().manual_seed(2))["F_h"]
    # each member on its own copy of the state, drawing from the same stream in the same order
    gen = torch.Generator().manual_seed(2)
    alone = []
    for name, member in person.members.items():
        view = sim.exclude("human").clone()
        view["human"] = members[name]
        alone.append(member(view, gen=gen)["F_h"])
    assert torch.equal(F, torch.where(state["member"] == 0, alone[0], alone[1]))
    assert not torch.equal(alone[0], alone[1])


def test_handed_its_draws_each_member_takes_its_own_rows(human_checkpoint):
    """A compiled tick hands the population ``[noise_dims, N]`` draws: the learned member the
    first ``latent`` rows, the panel's people the rest (comanip.humans.base)."""
    cfg = population_cfg(human_checkpoint)
    person = make_human(cfg, float(cfg.plant.dt))
    learned_dims = person.members["cvae"].noise_dims
    assert person.noise_dims == learned_dims + person.members["parametric"].noise_dims == 11
    n = 64
    state = person.initial_state(n)
    person.reset(state, torch.ones(n, dtype=torch.bool), torch.arange(n) % 6,
                 torch.full((n,), 6.0), torch.ones(n), torch.Generator().manual_seed(1),
                 torch.zeros(n))  # fmt: skip
    sim = TensorDict({"x": torch.rand(n) * 0.2, "v": torch.rand(n) * 0.1, "G_H": torch.ones(n),
                      "F_h": torch.zeros(n), "tick": torch.full((n,), 3, dtype=torch.long)},
                     batch_size=[n])  # fmt: skip
    noise = torch.randn(person.noise_dims, n, generator=torch.Generator().manual_seed(2))
    members = state.clone()
    sim["human"] = state
    F = person(sim, noise=noise)["F_h"]
    alone = []
    for (name, member), rows in zip(person.members.items(),
                                    (noise[:learned_dims], noise[learned_dims:]), strict=True):
        view = sim.exclude("human").clone()
        view["human"] = members[name]
        alone.append(member(view, noise=rows)["F_h"])
    assert torch.equal(F, torch.where(state["member"] == 0, alone[0], alone[1]))


def test_population_runs_in_the_env_and_is_seeded(human_checkpoint, intent_checkpoint):
    cfg = population_cfg(human_checkpoint, "agent=ann", f"intent.checkpoint={intent_checkpoint}")

    def traces(seed):
        env = comanip.make_env(cfg, batch_size=6, record=True, seed=seed, prepare=True)
        td = env.reset()
        for _ in range(4):
            td = env.step(td.set("action", torch.full((6,), 2)))["next"]
        return env.trace_arrays()["F_h"][:, :160], env.sim["human"]["member"].clone()

    (F_a, m_a), (F_b, m_b), (F_c, _) = traces(3), traces(3), traces(4)
    assert torch.isfinite(F_a).all() and torch.equal(F_a, F_b) and torch.equal(m_a, m_b)
    assert not torch.equal(F_a, F_c)


@pytest.mark.parametrize("weight", [-0.1, 1.5])
def test_a_weight_outside_0_1_is_refused(human_checkpoint, weight):
    with pytest.raises(ConfigError, match="human.cvae_weight"):
        validate(population_cfg(human_checkpoint, f"human.cvae_weight={weight}"))
