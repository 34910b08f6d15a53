"""The gain schedule: I = 0 gives G_nom, G_H stays in [G_min, G_max], fixed gains pin G_H."""

from __future__ import annotations

import math

import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict

from comanip.sim.schedule import GainSchedule


def make():
    return GainSchedule(0.33, 1.0, 2.68, c=1.0, alpha=3.0, I_lim=2.0, dt=0.008)


def td(K, mult, G_fixed=math.nan, I=0.0):
    n = len(K)
    return TensorDict(
        {
            "K_HII": torch.tensor(K, dtype=torch.float32),
            "multiplier": torch.tensor(mult, dtype=torch.float32),
            "G_fixed": torch.full((n,), G_fixed),
            "I": torch.full((n,), I),
        },
        [n],
    )


def test_zero_integral_is_nominal():
    assert make().gain(torch.zeros(1)).item() == torch.tensor(1.0).item()
    out = make()(td([0.0], [1.0]))
    assert abs(out["G_H"].item() - 1.0) < 1e-6


def test_sustained_intent_reaches_the_bounds():
    s = make()
    d = td([1.0], [5.0])
    for _ in range(500):
        d = s(d)
    assert d["G_H"].item() > 2.6
    d["K_HII"] = torch.tensor([-1.0])
    for _ in range(1000):
        d = s(d)
    assert d["G_H"].item() < 0.36


def test_fixed_gain_is_pinned():
    out = make()(td([1.0], [5.0], G_fixed=2.68))
    assert out["G_H"].item() == torch.tensor(2.68).item()


@settings(max_examples=60, deadline=None)
@given(
    K=st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), min_size=1, max_size=300),
    mult=st.lists(st.sampled_from([5.0, 2.0, 1.0, 0.5, 0.2]), min_size=1, max_size=300),
)
def test_gain_stays_in_bounds(K, mult):
    s = make()
    d = td([0.0], [1.0])
    for k in range(max(len(K), len(mult))):
        d["K_HII"] = torch.tensor([K[k % len(K)]], dtype=torch.float32)
        d["multiplier"] = torch.tensor([mult[k % len(mult)]])
        d = s(d)
        g = d["G_H"].item()
        assert 0.33 - 1e-6 <= g <= 2.68 + 1e-6
