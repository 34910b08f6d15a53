"""A population to train on: each episode's person drawn from a mixture of the learned person
(the C-VAE) and the training panel's synthetic people, with configurable weights.

An agent tuned to one person learns that person's habits; drawing the person per episode
makes it find a gain schedule that helps several kinds of people (docs/models.md,
"Training for transfer"). Both members step every tick (their states stay valid whatever an
episode draws); the drawn member's force is the episode's. The draw uses the env's generator,
so a seeded env draws the same people.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from omegaconf import DictConfig
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase

from comanip.config import USE_ONLY, require, schema
from comanip.humans.base import Person
from comanip.humans.cvae import CVAEHumanConfig
from comanip.humans.parametric import ParametricHumanConfig

MEMBERS = ("cvae", "parametric")  # the member index stored per episode under human/member
SHARED = ("x", "v", "G_H", "F_h", "tick")  # what the members read from the env's state


class PopulationHuman(TensorDictModuleBase):
    """The learned person or one of the panel's people, drawn per episode.

    ``subject`` (the env's) picks each member's person, modulo how many it has: the panel's
    people, and the learned person's (one average person, or its people with subject
    identity)."""

    in_keys = ["x", "v", "G_H", "F_h", "tick", "human"]
    out_keys = ["F_h", "human"]

    def __init__(self, learned: Person, panel: Person, cvae_weight: float):
        super().__init__()
        self.members = {"cvae": learned, "parametric": panel}
        self.cvae_weight = float(cvae_weight)
        # a uniform subject gives each member's people an equal share: 150 for 50 and 6
        self.n_subjects = math.lcm(learned.n_subjects, panel.n_subjects)
        self.noise_dims = learned.noise_dims + panel.noise_dims  # in MEMBERS' order

    def initial_state(self, batch: int) -> TensorDict:
        state = {name: m.initial_state(batch) for name, m in self.members.items()}
        state["member"] = torch.zeros(batch, dtype=torch.long)
        return TensorDict(state, batch_size=[batch])

    def reset(self, state, mask, subject, fitts_id, G_H0, gen, x0) -> None:
        n = int(mask.sum())
        if n == 0:
            return
        learned = torch.rand(n, generator=gen) < self.cvae_weight
        state["member"][mask] = torch.where(learned, 0, 1)
        for name, m in self.members.items():
            m.reset(state[name], mask, subject % m.n_subjects, fitts_id, G_H0, gen, x0)

    def forward(self, td: TensorDictBase, gen: torch.Generator | None = None,
                noise: torch.Tensor | None = None) -> TensorDictBase:  # fmt: skip
        s = td["human"]
        forces, start = [], 0
        for name, m in self.members.items():
            view = {**{k: td[k] for k in SHARED}, "human": s[name]}
            mine = None if noise is None else noise[start : start + m.noise_dims]
            start += m.noise_dims
            forces.append(m(view, gen=gen, noise=mine)["F_h"])
        td["F_h"] = torch.where(s["member"] == 0, forces[0], forces[1])
        return td


@schema("human", "population")
@dataclass
class PopulationHumanConfig(CVAEHumanConfig):
    """A mixture of the learned person (its fields: the C-VAE's, fitted as ``human=cvae``
    fits it) and the synthetic people of ``panel`` (the training panel)."""

    kind: str = field(default="population", metadata=USE_ONLY)
    # probability that an episode's person is the learned one (else one of the panel's)
    cvae_weight: float = field(default=0.5, metadata=USE_ONLY)

    def validate(self) -> None:
        require(self.kind == "population", "kind", "must be 'population' for this schema")
        require(0.0 <= self.cvae_weight <= 1.0, "cvae_weight", "must be in [0, 1]")
        self._as_cvae().validate()

    def _as_cvae(self) -> CVAEHumanConfig:
        fields = {k: getattr(self, k) for k in CVAEHumanConfig.__dataclass_fields__}
        return CVAEHumanConfig(**{**fields, "kind": "cvae"})

    def build(self, cfg: DictConfig, dt: float) -> PopulationHuman:
        learned = self._as_cvae().build(cfg, dt)
        panel = ParametricHumanConfig().build(cfg, dt)
        return PopulationHuman(learned, panel, self.cvae_weight)
