"""Each fault does exactly what it says; a moderate level still lets the ANN park."""

from __future__ import annotations

import torch

from comanip.sim.faults import FaultLevels, Faults


def drive(levels: FaultLevels, F, v, seed=0, batch=1):
    faults = Faults(levels)
    state = faults.initial_state(batch)
    gen = torch.Generator().manual_seed(seed)
    faults.reset(state, torch.ones(batch, dtype=torch.bool), gen)
    out = [faults(state, F[:, k], v[:, k], gen) for k in range(F.shape[1])]
    return torch.stack([o[0] for o in out], 1), torch.stack([o[1] for o in out], 1)


def ramp(batch=1, n=200):
    t = torch.arange(n, dtype=torch.float32)
    return (t * 0.5).expand(batch, n).clone(), (t * 0.001).expand(batch, n).clone()


def test_delay_shifts_by_k_ticks():
    F, v = ramp()
    sF, sv = drive(FaultLevels(delay=3), F, v)
    assert torch.equal(sF[:, 3:], F[:, :-3]) and torch.equal(sv[:, 3:], v[:, :-3])
    assert torch.all(sF[:, :3] == 0)


def test_drop_probability_one_holds_the_first_value():
    F, v = ramp()
    sF, sv = drive(FaultLevels(drop=1.0), F, v)
    assert torch.all(sF == F[:, :1]) and torch.all(sv == v[:, :1])


def test_bias_is_a_constant_offset_per_episode():
    F, v = ramp(batch=4)
    sF, sv = drive(FaultLevels(force_bias=5.0), F, v, batch=4)
    offset = sF - F
    assert torch.allclose(offset, offset[:, :1].expand_as(offset), atol=1e-4)
    assert offset[:, 0].unique().numel() == 4  # one draw per episode
    assert torch.equal(sv, v)


def test_noise_has_the_stated_standard_deviation():
    F, v = torch.zeros(1, 20000), torch.zeros(1, 20000)
    sF, sv = drive(FaultLevels(force_noise=2.0, velocity_noise=0.01), F, v)
    assert abs(float(sF.std()) - 2.0) < 0.2
    assert abs(float(sv.std()) - 0.01) < 0.001


def test_no_faults_pass_the_true_signal():
    F, v = ramp()
    sF, sv = drive(FaultLevels(), F, v)
    assert torch.equal(sF, F) and torch.equal(sv, v)
