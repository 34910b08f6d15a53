"""The C-VAE person: modules, loss pieces, stepping equals sequence runs, in the env."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

import comanip
from comanip.artifacts.checkpoints import CheckpointError, save_checkpoint
from comanip.artifacts.keys import digest
from comanip.config import ConfigError
from comanip.humans.cvae import (
    CVAE,
    CVAEHuman,
    build,
    decoder_module,
    encoder_module,
    fit_settings,
    gain_rate,
    kl_divergence,
    load_cvae,
    perceived,
    xi,
)
from comanip.sim.task import zone_width
from comanip.stages import fidelity
from comanip.stages.fit_human import batch_tensors

AVERAGE = ["human=cvae", "human.subject_dim=0"]  # the thesis' one average person's shape
SUBJECTS = list(range(6))  # the default panel's subjects, for a model with identity


def model(seed: int = 0, zone: bool = True, identity: bool = False,
          near_zone: bool = False) -> CVAE:  # fmt: skip
    """An untrained person of the default size; ``identity``: a 2-vector per subject (the
    default person's shape), else one average person; ``near_zone``: the vector read again
    near the zone (``human.identity_near_zone``)."""
    torch.manual_seed(seed)
    m = CVAE(40, [8, 16], 5, 8, 32, condition_on_id=True, condition_on_gain=True,
             condition_on_zone=zone, n_subjects=len(SUBJECTS) if identity else 0,
             subject_dim=2 if identity else 0, subject_init=1.0,
             identity_near_zone=near_zone)  # fmt: skip
    if zone:
        m.task_D.fill_(0.4)
    m.mean.copy_(torch.tensor([10.0, 0.1, 1.0, 0.2]))
    m.std.copy_(torch.tensor([15.0, 0.1, 0.8, 0.15]))
    return m.eval()


def trial(T: int = 300, seed: int = 1) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    t = torch.arange(T) * 0.008
    F = 20 * torch.sin(t) + torch.randn(T, generator=g)
    v = 0.2 * torch.sin(t / 2) ** 2
    G = 1.0 + 0.5 * torch.sin(t)
    d2t = 0.4 - torch.cumsum(v, 0) * 0.008
    d2t[0] = 0.4  # the cart starts at rest at x = 0
    return torch.stack([F, v, G, d2t], 1)


def test_module_family_shapes():
    m = model()
    td = TensorDict({"cvae_window": torch.randn(5, 7, 40, 4)}, [5, 7])
    encoder_module(m)(td)
    assert td["mu"].shape == (5, 7, 8) and td["logvar"].shape == (5, 7, 8)
    td["z"] = td["mu"]
    td["condition"] = torch.randn(5, 7, 4)  # d2t, ID, gain, d2t in half zone widths
    decoder_module(m)(td)
    assert td["F_h_next"].shape == (5, 7)


def test_kl_and_xi_law():
    mu, logvar = torch.zeros(3, 8), torch.zeros(3, 8)
    assert torch.allclose(kl_divergence(mu, logvar), torch.zeros(3))
    assert kl_divergence(torch.ones(1, 8), torch.zeros(1, 8)).item() == pytest.approx(4.0)
    d = torch.tensor([0.0, 0.05, 1.0])
    scale = xi(d, 1.0, 0.05)
    assert scale[0] == 0 and scale[1].item() == pytest.approx(
        1 - torch.exp(torch.tensor(-1.0)).item()
    )
    assert scale[2].item() == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("rate", [1.0, 0.05])
@pytest.mark.parametrize("zone", [False, True])
@pytest.mark.parametrize("incremental", [False, True])
def test_stepping_tick_by_tick_equals_the_whole_sequence(incremental, zone, rate):
    """The person a tick at a time (the window convolved whole, or its encoder's columns
    moved on, the compiled tick's way) pushes what the teacher-forced sequence predicts
    (also with the zone among the decoder's conditions, and with a perceived gain that lags
    the trial's changing one)."""
    m = model(zone=zone)
    seq = trial()
    windows, d2t, _, _ = batch_tensors([seq], 40)
    with torch.no_grad():
        y, _, _ = m(windows, d2t, torch.tensor([[6.0]]), gain_rate=rate)
    whole = m.force(y[0])
    person = CVAEHuman(m, D=0.4, xi_0=0.0, xi_lambda=0.05, force_limit=1e9,
                       incremental=incremental, gain_rate=rate)  # fmt: skip
    state = person.initial_state(1)
    person.reset(state, torch.tensor([True]), torch.tensor([0]), torch.tensor([6.0]),
                 seq[0:1, 2], torch.Generator(), torch.zeros(1))  # fmt: skip
    stepped = []
    for k in range(len(seq) - 1):
        td = TensorDict(
            {"F_h": seq[k : k + 1, 0], "v": seq[k : k + 1, 1], "x": 0.4 - seq[k : k + 1, 3],
             "G_H": seq[k + 1 : k + 2, 2], "human": state},
            [1],
        )  # fmt: skip
        person(td)
        stepped.append(td["F_h"][0])
    assert torch.allclose(torch.stack(stepped), whole, atol=1e-5, rtol=1e-5)


def test_the_perceived_gain_lags_a_change_and_is_the_gain_when_it_is_constant():
    """First order: after n ticks of a step the perceived gain has moved 1 - (1 - a)^n of
    it; a constant gain is perceived as itself, exactly (a fixed-gain person is unchanged)."""
    step_up = torch.cat((torch.full((1, 10), 1.0), torch.full((1, 50), 3.0)), 1)
    seen = perceived(step_up, 0.1)
    assert torch.equal(seen[:, :10], step_up[:, :10])
    n = torch.arange(1, 51, dtype=torch.float32)
    assert torch.allclose(seen[0, 10:], 1.0 + 2.0 * (1.0 - 0.9**n), atol=1e-5)
    flat = torch.full((2, 30), 1.7)
    assert torch.equal(perceived(flat, 0.1), flat) and torch.equal(perceived(step_up, 1.0), step_up)
    assert gain_rate(0.0, 0.008) == 1.0 and gain_rate(0.4, 0.008) == pytest.approx(0.02)


def test_a_lagged_gain_changes_the_person_only_where_the_gain_changes():
    """The same trial at one fixed gain: the same forces whatever the lag; with the gain
    changing along the trial the lagged person pushes otherwise."""
    m, seq = model(), trial()
    fixed = seq.clone()
    fixed[:, 2] = 1.3
    out = {}
    for name, s in (("fixed", fixed), ("changing", seq)):
        windows, d2t, _, _ = batch_tensors([s], 40)
        with torch.no_grad():
            out[name] = [m(windows, d2t, torch.tensor([[6.0]]), gain_rate=r)[0]
                         for r in (1.0, 0.05)]  # fmt: skip
    assert torch.equal(out["fixed"][0], out["fixed"][1])
    assert not torch.allclose(out["changing"][0], out["changing"][1], atol=1e-3)


@pytest.mark.parametrize("window, channels, kernel", [
    (40, [8, 16], 5), (40, [8, 16, 16], 3), (33, [6], 5), (41, [4, 4], 4)])  # fmt: skip
def test_moving_the_encoders_columns_on_equals_convolving_the_window(window, channels, kernel):
    """``Encoder.advance`` / ``from_columns`` (one new column per layer a tick) give the
    (mu, log var) of convolving the moved window whole, tick after tick, for any layer
    count, kernel and window length (odd lengths leave rows no strided output reads)."""
    torch.manual_seed(0)
    enc = CVAE(window, channels, kernel, 8, 32).encoder
    rows = torch.randn(16, window + 50, 4)
    state = enc.columns(rows[:, :window])
    for t in range(1, 51):
        state = enc.advance(state, rows[:, t + window - kernel : t + window])
        for a, b in zip(enc.from_columns(state), enc(rows[:, t : t + window]), strict=True):
            torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5)


def test_the_moving_person_restarts_an_episode_as_the_whole_window_person_does():
    """Episodes reset at other ticks (a batch's way): the incremental person lays out the
    reset episode's columns and pushes what the whole-window person pushes, the same draws."""
    m = model()
    people = [CVAEHuman(m, D=0.4, xi_0=0.2, xi_lambda=0.05, force_limit=1e9,
                        incremental=on) for on in (False, True)]  # fmt: skip
    states = [p.initial_state(3) for p in people]
    g = torch.Generator().manual_seed(3)
    x, v, F = torch.zeros(3), torch.zeros(3), torch.full((3,), 5.0)
    for k in range(120):
        mask = torch.tensor([k == 0, k in (0, 45), k in (0, 80)])
        eps = torch.randn(8, 3, generator=g)
        forces = []
        for person, state in zip(people, states, strict=True):
            n = int(mask.sum())
            person.reset(state, mask, torch.zeros(n, dtype=torch.long), torch.full((n,), 6.0),
                         torch.full((n,), 1.2), g, torch.zeros(n))  # fmt: skip
            td = TensorDict({"F_h": F, "v": v, "x": x,
                             "G_H": torch.full((3,), 1.2), "human": state}, [3])  # fmt: skip
            forces.append(person(td, noise=eps)["F_h"])
        torch.testing.assert_close(forces[1], forces[0], rtol=1e-4, atol=1e-4)
        F = forces[0]
        v = 0.9 * v + 0.001 * F
        x = x + 0.008 * v


def test_the_zone_condition_puts_the_zones_edge_at_one_place_for_every_id():
    m = model(zone=True)
    for fid in (4.0, 6.0):
        half = zone_width(0.4, fid) / 2
        d2t = torch.tensor([-half, 0.0, half, 0.4])
        u = m.zone(d2t, torch.tensor(fid))
        edge = float(torch.asinh(torch.tensor(1.0)))
        assert u[0] == pytest.approx(-edge, rel=1e-5) and u[2] == pytest.approx(edge, rel=1e-5)
        assert u[1] == 0.0 and u[3] > u[2]  # far away: larger, log-compressed
    assert model(zone=False).decoder.lstm.input_size + 1 == m.decoder.lstm.input_size


def test_the_near_zone_identity_acts_at_the_zone_and_fades_along_the_reach():
    m = model(identity=True, near_zone=True)
    person = m.person(torch.tensor([0, 3])).detach()
    d2t = torch.tensor([0.0, 0.04, 0.4]).expand(2, 3)  # in the zone, last tenth, the start
    c = m.condition(d2t, torch.tensor(6.0), torch.ones(2, 3), person)
    plain = model(identity=True).condition(d2t, torch.tensor(6.0), torch.ones(2, 3), person)
    assert torch.equal(c[..., : plain.shape[-1]], plain)  # the other conditions unchanged
    near = c[..., plain.shape[-1]:]
    assert torch.allclose(near[:, 0], person)  # in the zone: the vector itself
    weight = near[..., 0] / person[:, None, 0]
    assert 0.25 < float(weight[0, 1]) < 0.4 and float(weight[0, 2]) < 0.04  # fading away
    assert m.decoder.lstm.input_size == model(identity=True).decoder.lstm.input_size + 2
    for identity, zone in ((False, True), (True, False)):
        with pytest.raises(ValueError, match="identity_near_zone needs"):
            model(zone=zone, identity=identity, near_zone=True)
    # the default person's key leaves the option out; setting it keys another model
    assert "identity_near_zone" not in fit_settings(comanip.compose(["human=cvae"]))
    on = fit_settings(comanip.compose(["human=cvae", "human.identity_near_zone=true"]))
    assert on["identity_near_zone"] is True and build(on, len(SUBJECTS)).identity_near_zone


def test_a_zone_conditioned_person_keeps_its_task_distance_through_a_checkpoint(tmp_path):
    cfg = comanip.compose(AVERAGE)
    m = build(fit_settings(cfg))
    m.task_D.fill_(0.37)
    save_checkpoint(tmp_path / "h.pt", "human", m.state_dict(), {"config": fit_settings(cfg)})
    loaded, _ = load_cvae(tmp_path / "h.pt", cfg)
    assert float(loaded.task_D) == pytest.approx(0.37)
    with pytest.raises(CheckpointError, match="condition_on_zone"):  # the thesis' conditions
        load_cvae(tmp_path / "h.pt", comanip.compose([*AVERAGE, "human.condition_on_zone=false"]))
    with pytest.raises(CheckpointError, match="subject_dim"):  # the default person's shape
        load_cvae(tmp_path / "h.pt", comanip.compose(["human=cvae"]))


def test_checkpoint_shape_mismatch_names_the_key(tmp_path):
    cfg = comanip.compose(AVERAGE)
    m = model()
    save_checkpoint(tmp_path / "h.pt", "human", m.state_dict(), {"config": fit_settings(cfg)})
    load_cvae(tmp_path / "h.pt", cfg)  # fits
    with pytest.raises(CheckpointError, match="hidden"):
        load_cvae(tmp_path / "h.pt", comanip.compose([*AVERAGE, "human.hidden=64"]))
    # a checkpoint whose settings ask for identity but that lists no subjects: refused, named
    save_checkpoint(tmp_path / "s.pt", "human", model(identity=True).state_dict(),
                    {"config": fit_settings(comanip.compose(["human=cvae"]))})  # fmt: skip
    with pytest.raises(CheckpointError, match="subject_dim=2 needs the subjects"):
        load_cvae(tmp_path / "s.pt")
    with pytest.raises(CheckpointError, match="not a 'intent' checkpoint"):
        from comanip.intent.estimator import load_intent_net

        load_intent_net(tmp_path / "h.pt")


def test_cvae_person_plugs_into_the_env(tmp_path):
    cfg = comanip.compose(["human=cvae"])  # the default person: a vector per subject
    save_checkpoint(tmp_path / "h.pt", "human", model(identity=True).state_dict(),
                    {"config": fit_settings(cfg), "subjects": SUBJECTS})  # fmt: skip
    for agent in ("fixed_max", "ann"):
        extra = [] if agent != "ann" else ["intent=none"]
        c = comanip.compose(["human=cvae", f"human.checkpoint={tmp_path / 'h.pt'}",
                             f"agent={agent}", *extra])  # fmt: skip
        env = comanip.make_env(c, batch_size=3, record=True, prepare=True)
        td = env.reset()
        for _ in range(5):
            td = env.step(td.set("action", torch.full((3,), 2)))["next"]
        F = env.trace_arrays()["F_h"][:, :200]
        assert torch.isfinite(F).all() and F.abs().max() > 0
        assert not torch.equal(F[0], F[1])  # latent noise: different profiles


@pytest.mark.slow
def test_fit_human_command_on_a_small_store(tmp_path):
    import json

    from comanip.fit_human import run as fit_human  # the command: prepares, then reports

    cfg = comanip.compose([
        "human=cvae", f"paths.cache={tmp_path / 'cache'}", "source.sessions=1",
        "human.epochs=2", "human.rollout_epochs=1", "human.rollout_batch=36",
        "human.recovery_trials=1", "fidelity.episodes=4", "fidelity.adaptive_episodes=2",
        "fidelity.recovery_episodes=2", "intent.epochs=2", "fidelity.reference_panels=2",
    ])  # fmt: skip
    report = fit_human(cfg, tmp_path)
    metrics = json.loads((tmp_path / "human_metrics.json").read_text())
    for key in ("val_recon_mse_normalized", "val_recon_rmse_N", "val_kl", "epochs_run"):
        assert key in metrics
    model, manifest = load_cvae(tmp_path / "human.pt", cfg)
    assert manifest["data_hash"] and manifest["normalizer"]["channels"] == [
        "F_h",
        "v",
        "G_H",
        "d2t",
    ]
    saved = json.loads((tmp_path / "fidelity.json").read_text())
    cells = saved["fidelity"]["cells"]
    assert {(c["condition"], c["id"]) for c in cells} == {
        (g, i) for g in ("min", "nom", "max") for i in (4, 6)
    }
    for c in cells:
        for k in ("F_ave", "movement_time", "effort"):
            assert f"{k}_sim" in c and f"{k}_data" in c and f"{k}_within_20pct" in c
    assert saved["heldout_people"]["panel_seed"] == cfg.panel.seed + 100
    assert "F_ave_sd_sim" in saved["fidelity"]["diversity"]
    ref = saved["subjects_reference"]  # the panels' spreads against each other
    assert ref["panels"] == [0, 100, 1000, 1001] and ref["of"] == 18
    assert 0 <= ref["pairwise_range"][0] <= ref["pairwise_mean"] <= ref["pairwise_range"][1] <= 18
    for part in ("fidelity", "heldout_people"):
        assert all(len(r["F_ave_between_range_sim"]) == 2 for r in saved[part]["subjects"])
    # the training subjects simulated, against themselves: as many people on both sides
    same = saved["fidelity"]["subjects_as_trained"]
    assert len(same) == 6 and all(r["people_sim"] == r["subjects_data"] for r in same)
    assert all(len(r["F_ave_between_redraw_range"]) == 2 for r in same)
    chance = saved["fidelity"]["subjects_floor_by_chance"]
    assert chance["pairs"] == 18 and 0 <= chance["all_within"] <= 1
    # the model's spread also averaged over draws (fidelity.spread_draws, 10 by default)
    assert all(r["draws"] == 10 and r["F_ave_between_sd_sim_mean"] > 0 for r in same)
    assert all(len(r["effort_between_sd_sim_draws"]) == 10 for r in same)
    lo, hi = same[0]["F_ave_between_mean_redraw_range"]  # one side's noise: narrower
    assert same[0]["F_ave_between_redraw_range"][0] <= lo < hi
    assert saved["fidelity"]["subjects_floor_by_chance_mean"]["pairs"] == 18
    assert "subjects_as_trained" not in saved["heldout_people"]  # they are other people
    adaptive = saved["adaptive_gains"]  # under the estimator's gains, against the panels
    assert len(adaptive["cells"]) == 8 and len(adaptive["recovery"]) == 4
    for fig in ("fig_fidelity_profiles.png", "fig_fidelity_metrics.png",
                "fig_fidelity_adaptive.png", "fig_subjects.png", "fig_subject_phases.png"):
        assert (tmp_path / fig).stat().st_size > 10_000
    assert report["human_metrics"]["epochs_run"] == 2
    assert saved["fitted_with"]["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    # the fit cached its metrics beside its checkpoint; a cache without them still reports
    cached = Path(comanip.prepare(cfg).human.checkpoint)
    assert json.loads(cached.with_suffix(".json").read_text())["epochs_run"] == 2
    cached.with_suffix(".json").unlink()
    (tmp_path / "again").mkdir()
    again = fit_human(cfg, tmp_path / "again")
    assert again["human_metrics"]["val_recon_rmse_N"] == metrics["val_recon_rmse_N"]


ROUNDS = "cvae_rounds"  # the spread person given a round (docs/results.md, session 34)
NOT_SPREAD = pytest.mark.xfail(strict=True, raises=AssertionError,
                               reason="not met yet: the default person's training subjects "
                               "simulated are 28-112 % as spread as the panel's "
                               "(docs/results.md)")  # fmt: skip
# met by the fit of fit seed 0 on the CPU it was read on (session 34: 18 of 18), not by the
# same fit on another (session 38: 17 of 18, G_nom ID 6 effort 1.33): floats that differ in
# their last bits give another person, so whether it holds depends on the machine
ROUNDS_SPREAD = pytest.mark.xfail(strict=False, raises=AssertionError,
                                  reason="met on one CPU, not on another (docs/results.md, "
                                  "session 38)")  # fmt: skip


@pytest.fixture(scope="module")
def person_fidelity(request, tmp_path_factory):
    """A learned person (``human=<param>``, the cache's, fitted on demand: the default ~17 min,
    ``cvae_rounds`` ~55 min on one thread) and its fidelity report."""
    from comanip.fit_human import run as fit_human  # the command: prepares, then reports

    person = request.param
    return person, fit_human(comanip.compose([f"human={person}"]),
                             tmp_path_factory.mktemp(f"fit_{person}"))  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("person_fidelity", ["cvae", ROUNDS], indirect=True)
@pytest.mark.parametrize("panel", ["fidelity", "heldout_people"])
def test_the_person_is_faithful_diverse_and_parks(panel, person_fidelity):
    """Against the training panel and a held-out one: the issue's floors, on 60 simulated
    episodes a cell, and the ANN controller's closed loop with the learned person."""

    from comanip.episodes.rollout import measure, run_episodes

    person, fitted = person_fidelity
    report = fitted[panel]
    for c in report["cells"]:
        assert c["success_sim"] >= 0.9, c
        for k in ("F_ave", "movement_time", "effort"):
            assert c[f"{k}_within_20pct"], (c["condition"], c["id"], k, c[f"{k}_rel_error"])
    assert all(o["sim"] == o["data"] for o in report["orderings"].values())
    d = report["diversity"]
    for k in ("F_ave", "movement_time"):  # non-zero, and of the order of one subject's spread
        assert 1 / 3 <= d[f"{k}_sd_sim"] / d[f"{k}_sd_data_within_subject"] <= 3
    for fid in (4, 6):
        cfg = comanip.prepare(comanip.compose(["agent=ann", f"human={person}", f"id={fid}"]))
        per = measure(cfg, run_episodes(cfg, 60, seed=3))
        assert np.mean([e["success"] for e in per]) >= 0.9


@pytest.mark.slow
@pytest.mark.parametrize("person_fidelity", [ROUNDS], indirect=True)
def test_the_rounds_person_holds_the_floors_under_adaptive_gains_and_recovers(person_fidelity):
    """Item 1 where layer two acts, on the person the report fitted (the default person's own
    test is in test_fidelity.py): every cell of both panels within the floors, recovery."""
    adaptive = person_fidelity[1]["adaptive_gains"]
    bad = [(r["panel"], r["id"], r["controller"], k) for r in adaptive["cells"]
           for k in (*fidelity.FLOORS, "success") if not r[k]["within"]]  # fmt: skip
    assert len(adaptive["cells"]) == 8 and not bad
    assert all(r["parked"] >= fidelity.RECOVERY_MIN for r in adaptive["recovery"])


@pytest.mark.slow
@pytest.mark.parametrize("person_fidelity", [pytest.param("cvae", marks=NOT_SPREAD),
                                             pytest.param(ROUNDS, marks=ROUNDS_SPREAD)],
                         indirect=True)  # fmt: skip
def test_the_persons_training_subjects_are_as_far_apart_as_the_panels(person_fidelity):
    """The between-subject floor where it is well posed: the six training subjects simulated
    against themselves, each cell's sd of their means within 30 % of the panel's, each one's
    trial-to-trial spread within the diversity floor."""
    rows = person_fidelity[1]["fidelity"]["subjects_as_trained"]
    assert len(rows) == 6
    assert all(r[f"{k}_within_ok"] for r in rows for k in ("F_ave", "movement_time", "effort"))
    # measured without the model's own noise (the mean over fidelity.spread_draws draws)
    assert all(r[f"{k}_between_mean_ok"] for r in rows for k in ("F_ave", "movement_time",
                                                                 "effort"))  # fmt: skip


def test_fit_human_keeps_the_learned_persons_overrides():
    """``fit_human human=cvae human.epochs=2`` fits for 2 epochs (the command once replaced the
    whole section by the C-VAE's defaults)."""
    from comanip.stages.fit_human import with_cvae

    given = comanip.compose(["human=cvae", "human.epochs=2"])
    assert with_cvae(given).human.epochs == 2
    assert with_cvae(comanip.compose([])).human.kind == "cvae"  # human=parametric: defaults


# --------------------------------------------------------------------------- adaptive-gain data
@pytest.fixture(scope="module")
def small_store(tmp_path_factory):
    """A one-session synthetic store (72 fixed-gain trials of the six panel subjects)."""
    from comanip.stages.resolve import resolve_store

    cache = tmp_path_factory.mktemp("cache")
    cfg = comanip.compose(["human=cvae", f"paths.cache={cache}", "source.sessions=1"])
    return cfg, resolve_store(cfg, progress=False, say=lambda *_: None)


def test_adaptive_gain_trials_record_the_panel_under_the_estimators_gains(small_store, tmp_path):

    from comanip.intent.estimator import IntentNet
    from comanip.intent.estimator import fit_settings as intent_settings
    from comanip.stages.fit_human import ADAPTIVE_CONTROLLERS, adaptive_gain_trials

    cfg, store = small_store
    # an untrained estimator of its own seed (the shared fixture's weights depend on test order)
    torch.manual_seed(0)
    intent_checkpoint = tmp_path / "intent.pt"
    net = IntentNet(cfg.intent.window, list(cfg.intent.hidden), cfg.intent.leaky_slope)
    save_checkpoint(intent_checkpoint, "intent", net.state_dict(), {"config": intent_settings(cfg)})
    cfg = comanip.compose(["human=cvae", f"paths.cache={cfg.paths.cache}", "source.sessions=1",
                           "human.adaptive_trials=2", f"intent.checkpoint={intent_checkpoint}"])
    trials = adaptive_gain_trials(cfg, store, progress=False)
    cells = {(t["subject"], t["id"], t["controller"]) for t in trials}
    assert cells == {(s, i, c) for s in range(6) for i in (4, 6) for c in ADAPTIVE_CONTROLLERS}
    assert len(trials) == 6 * 2 * 2 * 2
    D = float(cfg.task.D)
    for t in trials:
        x = t["channels"]
        assert x.shape[1] == 4 and torch.isfinite(x).all()
        assert float(x[0, 3]) == pytest.approx(D) and float(x[0, 1]) == 0.0  # from rest
        assert float(x[:, 2].min()) >= cfg.plant.G_min - 1e-6
        assert float(x[:, 2].max()) <= cfg.plant.G_max + 1e-6
    # the gain changes within a trial (never in the fixed-gain protocol), most under random
    # multipliers
    spans = {c: np.mean([float(t["channels"][:, 2].max() - t["channels"][:, 2].min())
                         for t in trials if t["controller"] == c]) for c in ADAPTIVE_CONTROLLERS}
    assert spans["ann"] > 0.01 and spans["random"] > spans["ann"]
    # seeded: the same data, also when the rest of a run compiles its tick (another stream)
    cfg.env.compile = True
    again = adaptive_gain_trials(cfg, store, progress=False)
    assert all(torch.equal(a["channels"], b["channels"]) for a, b in zip(trials, again,
                                                                         strict=True))


def test_the_gain_loop_makes_an_adaptive_trials_gains_again_from_its_motion(small_store,
                                                                            tmp_path):
    """Fed a recorded adaptive trial's own (v, F_h), the closed loop's estimator, schedule
    (with the trial's recorded multipliers) and shield give back the gain the env applied,
    tick by tick; a fixed-gain trial (no multipliers) keeps its recorded gain."""
    from comanip.intent.estimator import IntentNet
    from comanip.intent.estimator import fit_settings as intent_settings
    from comanip.stages.fit_human import GainLoop, adaptive_gain_trials, held

    cfg, store = small_store
    torch.manual_seed(3)  # an estimator whose K_HII moves the gain visibly
    net = IntentNet(cfg.intent.window, list(cfg.intent.hidden), cfg.intent.leaky_slope)
    with torch.no_grad():
        for w in net.weights():
            w.mul_(4.0)
    path = tmp_path / "intent.pt"
    save_checkpoint(path, "intent", net.state_dict(), {"config": intent_settings(cfg)})
    cfg = comanip.compose(["human=cvae", f"paths.cache={cfg.paths.cache}", "source.sessions=1",
                           "human.adaptive_trials=1", f"intent.checkpoint={path}"])
    trials = adaptive_gain_trials(cfg, store, progress=False)
    table = torch.tensor(list(cfg.env.multipliers))
    for t in trials:
        m = t["multiplier"]
        assert len(m) == len(t["channels"]) and torch.isin(m, table).all()
        assert (m == 1.0).all() if t["controller"] == "ann" else len(set(m.tolist())) > 1
    fixed = trials[0]["channels"].clone()
    fixed[:, 2] = float(cfg.plant.G_max)
    seqs = [t["channels"] for t in trials] + [fixed]
    T = max(len(s) for s in seqs)
    G_rec = torch.stack([torch.cat((s[:, 2], s[-1:, 2].expand(T - len(s)))) for s in seqs])
    loop = GainLoop.of(cfg)
    loop.start(held([t["multiplier"] for t in trials] + [None], T), G_rec)
    made = []
    for k in range(T):
        made.append(loop.gain(k))
        F = torch.stack([s[min(k, len(s) - 1), 0] for s in seqs])
        v = torch.stack([s[min(k, len(s) - 1), 1] for s in seqs])
        loop.observe(v, F)
    made = torch.stack(made, 1)
    for b, s in enumerate(seqs):
        assert torch.allclose(made[b, : len(s)], s[:, 2], atol=1e-5), b
    assert float((G_rec[:-1].amax(1) - G_rec[:-1].amin(1)).max()) > 0.1  # it had work to do
    assert torch.equal(made[-1], G_rec[-1])


@pytest.mark.parametrize("option", ["adaptive_trials", "recovery_trials"])
def test_simulated_trials_are_refused_for_recorded_people(tmp_path, small_store, option):
    from comanip.artifacts.store import TrialStore, write_store
    from comanip.stages import fit_human

    cfg, store = small_store
    recorded = write_store(tmp_path / "rec", store.trials[:4], [store.trial(i) for i in range(4)],
                           source="csv:/data/people", D=float(store.manifest["D"]),
                           config_hash="import")  # fmt: skip
    make = {"adaptive_trials": fit_human.adaptive_gain_trials,
            "recovery_trials": fit_human.recovery_trials}[option]  # fmt: skip
    with pytest.raises(ConfigError, match=f"human.{option}.*recorded trials"):
        make(cfg, TrialStore.load(recorded), progress=False)


def test_recovery_trials_start_at_rest_outside_the_zone_and_park(small_store):
    """Each subject and ID from rest short of the zone or past it, under one fixed gain a
    trial; the panel's people correct into the zone; the same draws on a second call."""
    from comanip.config import CONDITIONS
    from comanip.sim.task import zone_width
    from comanip.stages.fit_human import RECOVERY_OFFSETS, recovery_trials

    cfg, store = small_store
    cfg = comanip.compose(["human=cvae", f"paths.cache={cfg.paths.cache}", "source.sessions=1",
                           "human.recovery_trials=3"])  # fmt: skip
    trials = recovery_trials(cfg, store, progress=False)
    assert sorted((t["subject"], t["id"]) for t in trials) == sorted(
        (s, i) for s in range(6) for i in (4, 6) for _ in range(3))
    gains = {float(cfg.plant[f"G_{c}"]) for c in CONDITIONS}
    D, sides = float(cfg.task.D), set()
    for t in trials:
        x, half = t["channels"], zone_width(D, t["id"]) / 2
        start = abs(float(x[0, 3])) / half  # in half zone widths from the target
        assert RECOVERY_OFFSETS[0] - 1e-4 <= start <= RECOVERY_OFFSETS[1] + 1e-4
        assert float(x[0, 1]) == 0.0  # at rest
        assert float(x[:, 2].min()) == float(x[:, 2].max())
        assert min(abs(float(x[0, 2]) - g) for g in gains) < 1e-6
        assert abs(float(x[-1, 3])) <= half  # ended parked in the zone
        sides.add(float(x[0, 3]) > 0)
    assert sides == {True, False}  # short of the zone and past it
    again = recovery_trials(cfg, store, progress=False)
    assert all(torch.equal(a["channels"], b["channels"]) for a, b in zip(trials, again,
                                                                         strict=True))


def test_rollout_replays_the_recorded_gain_tick_by_tick(intent_checkpoint):
    """A fixed-gain trial and the same trial with its gain stepped up half way: the same
    recorded motion, so only the replayed gain can tell the losses apart."""
    from comanip.sim.plant import make_plant
    from comanip.stages.fit_human import GainLoop, rollout_loss

    m, plant = model(), make_plant(comanip.compose([]))
    constant = trial(200)
    constant[:, 2] = 1.0
    stepped = constant.clone()
    stepped[100:, 2] = 3.0
    with torch.no_grad():
        losses = [float(rollout_loss(m, plant, [s], [6.0], 40, 10, 0.3, 1.0, None, D=0.4))
                  for s in (constant, constant.clone(), stepped)]  # fmt: skip
    assert losses[0] == losses[1] and losses[2] != losses[0]
    # a lagged perceived gain: nothing changes at a constant gain, the stepped trial does
    with torch.no_grad():
        lagged = [float(rollout_loss(m, plant, [s], [6.0], 40, 10, 0.3, 1.0, None, D=0.4,
                                     rate=0.05)) for s in (constant, stepped)]  # fmt: skip
    assert lagged[0] == losses[0] and lagged[1] != losses[2]
    # the gain loop keeps a trial without multipliers (a fixed-gain one) on its recorded gain
    loop = GainLoop.of(comanip.compose([f"intent.checkpoint={intent_checkpoint}"]))
    with torch.no_grad():
        looped = [float(rollout_loss(m, plant, [s], [6.0], 40, 10, 0.3, 1.0, None, D=0.4,
                                     multipliers=[None], loop=loop)) for s in (constant, stepped)]
    assert looped == [losses[0], losses[2]]


@pytest.mark.slow
def test_the_fit_trains_and_validates_on_the_recovery_trials_too(small_store):
    from comanip.stages.fit_human import fit_model

    cfg, store = small_store
    cfg = comanip.compose(["human=cvae", f"paths.cache={cfg.paths.cache}", "source.sessions=1",
                           "human.recovery_trials=1", "human.epochs=1", "human.rollout_epochs=1",
                           "human.rollout_batch=64"])  # fmt: skip
    _, metrics = fit_model(cfg, store, progress=False)
    assert metrics["recovery_trials"] == 6 * 2 and metrics["adaptive_trials"] == 0
    assert metrics["train_trials"] + metrics["validation_trials"] == len(store.trials) + 12
    assert np.isfinite(metrics["rollout_history"][0]["rollout_loss"])


def test_the_roughness_gap_is_zero_on_the_records_force_and_grows_as_it_smooths():
    """The closed loop's roughness term: nothing for the recorded force itself, more the
    smoother the simulated one; ticks after a trial (mask 0) do not count; added to the
    rollout loss only with a weight."""
    from comanip.sim.plant import make_plant
    from comanip.stages.fit_human import rollout_loss, roughness_gap

    s = trial(300)
    F = torch.stack((s[:, 0], trial(300, seed=2)[:, 0]))
    mask = torch.ones_like(F)
    mask[1, 250:] = 0.0
    assert float(roughness_gap(F, F, mask)) == 0.0
    padded = F.clone()
    padded[1, 251:] = 1e3  # after its end: not counted
    assert float(roughness_gap(padded, F, mask)) == pytest.approx(0.0, abs=1e-10)

    def smoothed(k: int) -> torch.Tensor:
        return torch.nn.functional.avg_pool1d(F[:, None], k, 1, k // 2, count_include_pad=False)[
            :, 0, : F.shape[1]]  # fmt: skip

    gaps = [float(roughness_gap(smoothed(k), F, mask)) for k in (3, 9, 27)]
    assert 0 < gaps[0] < gaps[1] < gaps[2]
    m, plant = model(), make_plant(comanip.compose([]))
    with torch.no_grad():
        plain = float(rollout_loss(m, plant, [s], [6.0], 40, 10, 0.3, 1.0, None, D=0.4))
        off = float(rollout_loss(m, plant, [s], [6.0], 40, 10, 0.3, 1.0, None, D=0.4,
                                 roughness_weight=0.0))  # fmt: skip
        on = float(rollout_loss(m, plant, [s], [6.0], 40, 10, 0.3, 1.0, None, D=0.4,
                                roughness_weight=1.0))  # fmt: skip
    assert off == plain and on > plain


def test_the_subject_gap_asks_for_each_subjects_level_not_each_trials():
    """Nothing on the record; a subject's trials off by as much either way cost nothing (its
    mean is right); one subject pushing harder throughout costs, more the harder; ticks after
    a trial do not count; a person with identity adds it to the rollout loss with a weight."""
    from comanip.sim.plant import make_plant
    from comanip.stages.fit_human import rollout_loss, subject_gap
    from tests.test_subjects import identity_model

    F = torch.stack([trial(200, seed=k)[:, 0] for k in range(4)])
    x = torch.cumsum(torch.rand(4, 200), 1) / 200
    masks = (torch.ones_like(F), torch.ones_like(x))
    who, scale = torch.tensor([0, 0, 1, 1]), torch.tensor(5.0)
    assert float(subject_gap((F, x), (F, x), masks, who, scale)) == 0.0
    base = F.abs() + 2.0  # (>= 2 N: a shift of 1 N keeps its sign)
    swapped = base + torch.tensor([[1.0], [-1.0], [0.0], [0.0]])  # subject 0's mean kept
    assert float(subject_gap((swapped, x), (base, x), masks, who, scale)) == pytest.approx(
        0.0, abs=1e-10)  # fmt: skip
    harder = [F.abs() * torch.tensor([[1.0], [1.0], [k], [k]]) for k in (1.2, 1.5)]
    gaps = [float(subject_gap((h, x), (F.abs(), x), masks, who, scale)) for h in harder]
    assert 0 < gaps[0] < gaps[1]
    ended = (masks[0].clone(), masks[1])
    ended[0][3, 150:] = 0.0
    late = F.clone()
    late[3, 150:] += 100.0  # after trial 3's end: not counted
    assert float(subject_gap((late, x), (F, x), ended, who, scale)) == 0.0
    s, m, plant = trial(300), identity_model(), make_plant(comanip.compose([]))
    with torch.no_grad():
        args = (m, plant, [s, trial(300, seed=2)], [6.0, 6.0], 40, 10, 0.3, 1.0, [0, 1])
        plain = float(rollout_loss(*args, D=0.4))
        on = float(rollout_loss(*args, D=0.4, subject_weight=1.0))
        per_trial = float(rollout_loss(*args, D=0.4, subject_weight=1.0, subject_by="trial"))
    assert on > plain and per_trial > plain
    # by trial: each trial is its own group, so subject 0's trials off either way now cost
    each = torch.arange(4)
    assert float(subject_gap((swapped, x), (base, x), masks, each, scale)) > 0.0
    assert float(subject_gap((F, x), (F, x), masks, each, scale)) == 0.0


def test_the_effort_gap_asks_for_each_trials_work():
    """Nothing on the record; pushing harder or moving faster costs, more the more; ticks
    outside the mask do not count; a swap between trials costs (each against its own); the
    rollout loss adds it with a weight."""
    from comanip.sim.plant import make_plant
    from comanip.stages.fit_human import effort_gap, rollout_loss
    from tests.test_subjects import identity_model

    level = torch.tensor([[1.0], [1.5], [2.0]])  # the trials push this much harder
    F = torch.stack([trial(200, seed=k)[:, 0] for k in range(3)]) * level
    v = torch.stack([trial(200, seed=k)[:, 1] for k in range(3)])
    mask = torch.ones_like(F)
    assert float(effort_gap((F, v), (F, v), mask)) == 0.0
    gaps = [float(effort_gap((k * F, v), (F, v), mask)) for k in (1.1, 1.3)]
    assert 0 < gaps[0] < gaps[1]
    assert float(effort_gap((F, 1.1 * v), (F, v), mask)) == pytest.approx(gaps[0])
    ended = mask.clone()
    ended[2, 150:] = 0.0
    late = F.clone()
    late[2, 150:] += 100.0  # after trial 2's end: not counted
    assert float(effort_gap((late, v), (F, v), ended)) == 0.0
    swapped = float(effort_gap((F.flip(0), v), (F, v), mask))  # the same mean work
    assert swapped > gaps[1]
    s, m, plant = trial(300), identity_model(), make_plant(comanip.compose([]))
    with torch.no_grad():
        args = (m, plant, [s, trial(300, seed=2)], [6.0, 6.0], 40, 10, 0.3, 1.0, [0, 1])
        plain = float(rollout_loss(*args, D=0.4))
        on = float(rollout_loss(*args, D=0.4, effort_weight=1.0))
    assert on > plain


def test_the_closed_loop_batches_group_by_length_or_draw_at_random():
    """by_length: the same groups of like length every epoch, in a seeded random order;
    shuffled: every trial once per epoch, other groups each epoch, the same for the same
    seed."""
    from comanip.stages.fit_human import rollout_batches

    seqs = {i: torch.zeros(100 + (37 * i) % 200, 4) for i in range(50)}
    idx = list(range(50))

    def epochs(how: str, seed: int = 0) -> list[list[list[int]]]:
        gen = torch.Generator().manual_seed(seed)
        return [rollout_batches(idx, seqs, 8, how, gen) for _ in range(3)]

    by_length = epochs("by_length")
    assert by_length[0] != by_length[1]  # the order
    groups = {tuple(sorted(b)) for b in by_length[0]}
    assert all({tuple(sorted(b)) for b in e} == groups for e in by_length)
    ordered = sorted(idx, key=lambda i: len(seqs[i]))
    assert groups == {tuple(sorted(ordered[k : k + 8])) for k in range(0, 50, 8)}
    shuffled = epochs("shuffled")
    for e in shuffled:
        assert sorted(i for b in e for i in b) == idx and len(e) == 7
    assert {tuple(sorted(b)) for b in shuffled[0]} != groups
    assert shuffled[0] != shuffled[1] and shuffled == epochs("shuffled")
    assert shuffled != epochs("shuffled", seed=1)


@pytest.mark.slow
def test_the_fit_makes_the_adaptive_trials_gains_again_in_its_closed_loop(small_store,
                                                                          intent_checkpoint):
    """``human.rollout_gain=estimator`` end to end: the closed loop runs the estimator on the
    simulated cart (another fine-tuning than replaying the recorded gains, from the same
    teacher-forced start)."""
    from comanip.stages.fit_human import fit_model

    cfg, store = small_store
    base = ["human=cvae", f"paths.cache={cfg.paths.cache}", "source.sessions=1",
            "human.adaptive_trials=1", "human.recovery_trials=0", "human.epochs=1",
            "human.rollout_epochs=1", "human.rollout_batch=128",
            f"intent.checkpoint={intent_checkpoint}"]  # fmt: skip
    runs = {g: fit_model(comanip.compose([*base, f"human.rollout_gain={g}"]), store,
                         progress=False)[1] for g in ("replay", "estimator")}  # fmt: skip
    assert runs["estimator"]["adaptive_trials"] == 6 * 2 * 2
    first = {g: r["rollout_history"][0]["rollout_loss"] for g, r in runs.items()}
    assert all(np.isfinite(v) for v in first.values()) and first["estimator"] != first["replay"]
    assert runs["estimator"]["history"] == runs["replay"]["history"]  # teacher forcing alike


def test_rollout_starts_the_cart_where_the_trial_started():
    """A person that pushes nothing leaves the cart where it starts: a trial resting short of
    the target costs nothing only if the rollout starts the plant there (not at x = 0)."""
    from comanip.sim.plant import make_plant
    from comanip.stages.fit_human import rollout_loss

    m, plant = model(), make_plant(comanip.compose([]))
    with torch.no_grad():
        m.decoder.out.weight.zero_()
        m.decoder.out.bias.zero_()
        m.mean[0] = 0.0  # the decoder's zero is 0 N
    resting = torch.zeros(150, 4)
    resting[:, 2], resting[:, 3] = 1.0, 0.013  # at rest 13 mm short of the target
    drifting = resting.clone()
    drifting[75:, 3] = 0.015  # the record moves on: a cart that stays is 2 mm off
    with torch.no_grad():
        losses = [float(rollout_loss(m, plant, [s], [6.0], 40, 10, 0.3, 1.0, None, D=0.4))
                  for s in (resting, drifting)]  # fmt: skip
    assert losses[0] == 0.0 and losses[1] > 0.0


def test_the_learned_persons_key_holds_its_adaptive_data(tmp_path, intent_checkpoint):
    """The fixed-gain person's key holds no estimator; with adaptive trials (the default) the key
    holds their number and the estimator that drove the gains (its content: another estimator,
    another person), and every closed-loop setting."""
    from comanip.artifacts.checkpoints import load_checkpoint, save_checkpoint
    from comanip.humans.cvae import cache_path

    fixed = ["human.recovery_trials=0", "human.adaptive_trials=0", "human.rollout_gain=replay"]
    base = comanip.compose(["human=cvae", f"paths.cache={tmp_path}", *fixed])
    old = digest({"data": "d", "fit": fit_settings(base)})
    assert cache_path(base, "d").name == f"cvae-{old}.pt"
    state, manifest = load_checkpoint(intent_checkpoint, "intent")
    other = tmp_path / "other.pt"
    save_checkpoint(other, "intent", {k: v + 1 for k, v in state.items()},
                    {"config": manifest["config"]})  # fmt: skip
    copy = tmp_path / "copy.pt"
    copy.write_bytes(Path(intent_checkpoint).read_bytes())

    def key(*extra, given=fixed):
        return cache_path(comanip.compose(["human=cvae", f"paths.cache={tmp_path}", *given,
                                           *extra]), "d")  # fmt: skip

    def adaptive(k: int, estimator=intent_checkpoint, *extra):
        return key(f"human.adaptive_trials={k}", "human.rollout_gain=estimator",
                   f"intent.checkpoint={estimator}", *extra, given=["human.recovery_trials=0"])

    with_ = adaptive(10)
    assert with_ != cache_path(base, "d") and with_ != adaptive(20)
    assert with_ != adaptive(10, other)
    assert with_ == adaptive(10, copy)  # its content, not where it lies
    assert adaptive(20) == key(f"intent.checkpoint={intent_checkpoint}",
                               given=["human.recovery_trials=0"])  # the default  # fmt: skip
    # recovery trials: their number, not the estimator (fixed gains)
    recover = key("human.recovery_trials=4")
    assert recover != cache_path(base, "d") and recover != key("human.recovery_trials=8")
    assert recover == key("human.recovery_trials=4", f"intent.checkpoint={other}")
    # ... and the shield they run under, when it is not the default (which keeps the old key)
    assert recover == key("human.recovery_trials=4", "safety.v_limit=1.0")
    assert recover != key("human.recovery_trials=4", "safety.v_limit=0.3")
    assert key("human.condition_on_zone=false") != cache_path(base, "d")  # another model
    # the perceived gain's lag: the same fit on fixed-gain trials, another with adaptive ones
    assert key("human.gain_tau=0.1") == cache_path(base, "d")
    assert with_ != adaptive(10, intent_checkpoint, "human.gain_tau=0.1")
    # the closed loop's gains: made again from the motion or replayed, two fits
    replayed = key("human.adaptive_trials=10", f"intent.checkpoint={intent_checkpoint}",
                   "human.rollout_gain=replay", given=["human.recovery_trials=0"])  # fmt: skip
    assert with_ != replayed
    # the roughness term, the force weight and identity: each another fit
    for setting in ("human.rollout_roughness_weight=0.5", "human.rollout_force_weight=0.3",
                    "human.subject_dim=0", "human.subject_init=0.1",
                    "human.rollout_subject_weight=1", "human.rollout_subject_by=trial",
                    "human.rollout_batches=shuffled", "human.rollout_effort_weight=10",
                    "human.identity_steps=10 human.identity_adaptive=false",
                    "human.identity_steps=10 human.identity_adaptive=false "
                    "human.identity_episodes=4"):  # fmt: skip
        assert key(*setting.split()) != cache_path(base, "d"), setting
    fixed_search = ["human.identity_steps=10", "human.identity_adaptive=false"]
    assert key(*fixed_search, "human.identity_target=spread") != key(*fixed_search)
    assert key(*fixed_search, "human.identity_target=level") == key(*fixed_search)
    assert key(*fixed_search, "human.identity_latent=true") != key(*fixed_search)
    assert key(*fixed_search, "human.identity_parking=true") != key(*fixed_search)
    assert key(*fixed_search, "human.identity_spread_weight=10") != key(*fixed_search)
    assert key(*fixed_search, "human.identity_common_noise=true") != key(*fixed_search)
    assert key(*fixed_search, "human.identity_common_noise=false") == key(*fixed_search)
    rounds = [*fixed_search, "human.identity_rounds=1"]
    assert key(*rounds) != key(*fixed_search)
    assert key(*rounds, "human.identity_round_steps=4") != key(*rounds)
    assert key(*rounds, "human.identity_round_roughness_weight=0.3") != key(*rounds)
    assert key(*rounds, "human.identity_round_spread_weight=100") != key(*rounds)
    # restarts: another fit; at none, out of the key, as is the stride they need
    spread = [*fixed_search, "human.identity_spread_weight=10"]
    assert key(*spread, "human.restarts=1") != key(*spread)
    assert key(*spread, "human.restarts=1", "human.restart_stride=3") != key(*spread,
                                                                              "human.restarts=1")
    assert key(*spread, "human.restarts=0", "human.restart_stride=1000") == key(*spread)
    # ... kept by the training panel's floors: another choice, made on those episodes under
    # the estimator's gains
    floors = [*spread, "human.restarts=1", "human.restart_choice=floors",
              f"intent.checkpoint={intent_checkpoint}"]  # fmt: skip
    assert key(*floors) != key(*spread, "human.restarts=1")
    assert key(*floors, f"intent.checkpoint={other}") != key(*floors)
    assert key(*floors, f"intent.checkpoint={copy}") == key(*floors)
    assert key(*spread, "human.restarts=1", "human.restart_choice=spread") == key(*spread,
                                                                                  "human.restarts=1")
    for setting in ("fidelity.episodes=30", "fidelity.adaptive_episodes=50",
                    "fidelity.recovery_episodes=50", "seed=1", "human.subject_scale=0.9",
                    "faults.force_noise=0.5"):  # fmt: skip
        assert key(*floors, setting) != key(*floors)
        assert key(*spread, "human.restarts=1", setting) == key(*spread, "human.restarts=1")
    assert key(*rounds, "human.identity_round_epochs=4", "human.identity_round_steps=8",
               "human.identity_round_episodes=16", "human.identity_round_spread_weight=0",
               "human.identity_round_roughness_weight=null") == key(*rounds)  # fmt: skip
    # ... at their defaults, out of the key: the people cached before them keep theirs
    assert key("human.rollout_batches=by_length", "human.rollout_subject_weight=0",
               "human.rollout_subject_by=subject", "human.rollout_effort_weight=0",
               "human.identity_steps=0",
               "human.identity_candidates=12", "human.identity_episodes=8",
               "human.identity_adaptive=true", "human.identity_target=level",
               "human.identity_latent=false", "human.identity_parking=false",
               "human.identity_spread_weight=0", "human.identity_rounds=0") == cache_path(
                   base, "d")  # fmt: skip
    # the identity search under the estimator's gains: the estimator is in its key too
    searched = key("human.identity_steps=10", f"intent.checkpoint={intent_checkpoint}")
    assert searched == key("human.identity_steps=10", f"intent.checkpoint={copy}")
    assert searched != key("human.identity_steps=10", f"intent.checkpoint={other}")
    # the search's settings are refused without it (they would key one model twice)
    with pytest.raises(ConfigError, match="identity_steps > 0"):
        key("human.identity_episodes=4")


def test_the_fixed_gain_person_keeps_the_key_it_was_cached_under():
    """The thesis' protocol's person (the default until the defaults changed) leaves the
    changed fields out of its key, as before they changed, so its cached fit and the agents
    trained with it stay valid; the new default holds them."""
    changed = ("subject_dim", "subject_init", "adaptive_trials", "rollout_gain",
               "rollout_roughness_weight")  # fmt: skip
    fixed = fit_settings(comanip.compose(["human=cvae_fixed_gain"]))
    assert not set(changed) & set(fixed) and fixed["rollout_force_weight"] == 0.3
    assert set(changed) <= set(fit_settings(comanip.compose(["human=cvae"])))
    # the digest of the default's key fields before the change (the code at 2faade9): golden
    assert digest(fixed) == "690e0915efe700b7"


def test_the_spread_preset_is_the_documented_search_of_the_default_person():
    """``human=cvae_spread`` is the default person's fit with the spread-weighted search after it:
    the same key as those overrides on the command line, another key than the default's."""
    search = ["human.identity_steps=30", "human.identity_target=spread",
              "human.identity_adaptive=false", "human.identity_latent=true",
              "human.identity_spread_weight=30"]  # fmt: skip
    preset = fit_settings(comanip.compose(["human=cvae_spread"]))
    assert preset == fit_settings(comanip.compose(["human=cvae", *search]))
    assert digest(preset) != digest(fit_settings(comanip.compose(["human=cvae"])))


def test_the_rounds_preset_is_the_spread_person_given_one_round():
    """``human=cvae_rounds`` is ``human=cvae_spread`` with the round of docs/results.md
    (session 34): the same key as those overrides, another than the spread person's."""
    rounds = ["human.identity_rounds=1", "human.identity_round_roughness_weight=0.3",
              "human.identity_round_spread_weight=100"]  # fmt: skip
    preset = fit_settings(comanip.compose(["human=cvae_rounds"]))
    assert preset == fit_settings(comanip.compose(["human=cvae_spread", *rounds]))
    assert digest(preset) != digest(fit_settings(comanip.compose(["human=cvae_spread"])))


@pytest.mark.parametrize("overrides, match", [
    (["human.adaptive_trials=0"], "needs human.adaptive_trials"),
    (["human.rollout_gain=teacher", "human.adaptive_trials=2"], "one of replay, estimator"),
])  # fmt: skip
def test_the_closed_loops_gain_refuses_what_it_cannot_do(overrides, match):
    from comanip.config import ConfigError

    with pytest.raises(ConfigError, match=f"human.rollout_gain.*{match}"):
        comanip.compose(["human=cvae", *overrides])


def test_the_closed_loops_batches_refuse_what_they_cannot_do():
    from comanip.config import ConfigError

    with pytest.raises(ConfigError, match="human.rollout_batches.*one of by_length, shuffled"):
        comanip.compose(["human=cvae", "human.rollout_batches=sorted"])


def test_the_perceived_gains_lag_keys_an_agent_only_when_set():
    """An agent trained with the learned person keys what the person does in simulation; the
    lag at its default (the gain itself) must leave every cached agent's key as it was."""
    from comanip.artifacts.keys import USE, section_key

    default = section_key(comanip.compose(["human=cvae"]), "human", USE)
    assert "gain_tau" not in default
    lagged = section_key(comanip.compose(["human=cvae", "human.gain_tau=0.1"]), "human", USE)
    assert lagged["gain_tau"] == 0.1
    population = section_key(comanip.compose(["human=population"]), "human", USE)
    assert "gain_tau" not in population


def test_decoder_cell_is_the_lstm_step_written_out():
    """What a compiled tick runs instead of ``nn.LSTM`` (which Dynamo refuses): one step of
    the same module, equal to float rounding, the state carried the same way."""
    dec = model().decoder
    g = torch.Generator().manual_seed(0)
    x = torch.randn(7, 1, dec.lstm.input_size, generator=g)
    state = tuple(torch.randn(1, 7, dec.lstm.hidden_size, generator=g) for _ in range(2))
    y_ref, (h_ref, c_ref) = dec.lstm(x, state)
    y, (h, c) = dec.cell(x, state)
    for a, b in ((y, y_ref), (h, h_ref), (c, c_ref)):
        torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-6)


def test_a_recorded_store_fits_its_person_with_the_defaults(tmp_path, small_store):
    """Recorded people have no panel to simulate: the default recovery and adaptive-gain trials
    (and with them the estimator in the closed loop) are dropped where the fit is resolved (the
    resolved config and the key say so), not refused; no estimator is fitted for them."""
    from comanip.artifacts.store import write_store
    from comanip.humans.cvae import cache_path
    from comanip.stages.resolve import prepare

    cfg, store = small_store
    fixed = [i for i, t in enumerate(store.trials) if t["condition"] != "adaptive"][:12]
    recorded = write_store(tmp_path / "rec", [store.trials[i] for i in fixed],
                           [store.trial(i) for i in fixed], source="csv:/data/people",
                           D=float(store.manifest["D"]), config_hash="import")  # fmt: skip
    given = comanip.compose(["human=cvae", f"paths.cache={tmp_path / 'cache'}",
                             f"data.store={recorded}", "human.epochs=1",
                             "human.rollout_epochs=0"])  # fmt: skip
    assert given.human.recovery_trials > 0 and given.human.adaptive_trials > 0  # the defaults
    assert given.human.rollout_gain == "estimator" and given.intent.kind == "none"
    said = []
    out = prepare(given, skip=("scalers", "agent"), say=said.append)
    assert out.human.recovery_trials == 0 and out.human.adaptive_trials == 0
    assert out.human.rollout_gain == "replay" and out.intent.checkpoint == "auto"
    assert not any("intent" in line for line in said), said  # nothing to make its gains
    metrics = json.loads(Path(out.human.checkpoint).with_suffix(".json").read_text())
    assert metrics["recovery_trials"] == 0 and metrics["adaptive_trials"] == 0
    assert metrics["train_trials"] + metrics["validation_trials"] == len(fixed)
    assert Path(out.human.checkpoint) == cache_path(out, metrics["data_hash"])
