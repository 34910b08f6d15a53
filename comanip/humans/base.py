"""The one interface every person model implements, and the env relies on.

A person is a TensorDict module over the env's per-tick state ``sim`` (batch ``[N]``):

- reads ``x``, ``v``, ``G_H`` (the cart and the gain after the last tick; the C-VAE also its
  last force ``F_h``) and its own state under ``"human"``; writes ``F_h`` for this tick;
- ``initial_state(N)``: its state for ``N`` episodes at rest (stored under ``"human"``);
- ``reset(state, mask, subject, fitts_id, G_H0, gen, x0)``: the masked entries start a trial
  as ``subject`` (an index in ``[0, n_subjects)``) at Fitts ID ``fitts_id`` with the gain
  ``G_H0``, the cart at rest at ``x0`` (0: the start of the reach; elsewhere, e.g. just
  outside the zone, a recovery), drawing any per-trial randomness from the env's generator
  ``gen``;
- ``n_subjects``: how many distinct people it can be (the synthetic panel: its subjects; the
  learned C-VAE person: 1, one stochastic person; the population: the panel's);
- ``noise_dims``: how many normal draws a tick takes per episode. A compiled tick
  (``env.compile``) draws them before each tick, outside the graph, and hands them in as
  ``noise`` (``[noise_dims, N]``); without it the person draws from ``gen``.

The parametric panel (:mod:`comanip.humans.parametric`), the C-VAE person
(:mod:`comanip.humans.cvae`) and the population of both (:mod:`comanip.humans.population`)
implement it. A new person model is one module here (its class
with these members and its schema, registered by ``@schema("human", NAME)``, whose
``build(cfg, dt)`` makes it) plus ``conf/human/NAME.yaml``; nothing else names it.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import torch
from omegaconf import DictConfig
from tensordict import TensorDict, TensorDictBase

from comanip.config import component


@runtime_checkable
class Person(Protocol):
    in_keys: list
    out_keys: list

    @property
    def n_subjects(self) -> int: ...

    @property
    def noise_dims(self) -> int: ...

    def initial_state(self, batch: int) -> TensorDict: ...

    def reset(self, state: TensorDict, mask: torch.Tensor, subject: torch.Tensor,
              fitts_id: torch.Tensor, G_H0: torch.Tensor, gen: torch.Generator | None,
              x0: torch.Tensor) -> None: ...  # fmt: skip

    def __call__(self, td: TensorDictBase, gen: torch.Generator | None = None,
                 noise: torch.Tensor | None = None) -> TensorDictBase: ...


def make_human(cfg: DictConfig, dt: float) -> Person:
    """The person in the loop, built by the schema of the composed ``human`` option."""
    return component(cfg, "human").build(cfg, dt)
