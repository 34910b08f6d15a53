"""Subject identity in the learned person: whom ``human.subject`` simulates, in the env, keys."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

import comanip
from comanip.artifacts import keys
from comanip.artifacts.checkpoints import save_checkpoint
from comanip.config import ConfigError
from comanip.humans.cvae import CVAE, fit_settings, people

SUBJECTS = [0, 1, 2, 3, 4, 5]  # the store's subject ids, in the model's order


def identity_model(seed: int = 0) -> CVAE:
    torch.manual_seed(seed)
    m = CVAE(40, [8, 16], 5, 8, 32, condition_on_id=True, condition_on_gain=True,
             n_subjects=len(SUBJECTS), subject_dim=2, condition_on_zone=True)  # fmt: skip
    m.task_D.fill_(0.4)
    m.mean.copy_(torch.tensor([10.0, 0.1, 1.0, 0.2]))
    m.std.copy_(torch.tensor([15.0, 0.1, 0.8, 0.15]))
    with torch.no_grad():  # people far apart, so that they push differently
        m.subjects.weight.copy_(torch.randn(len(SUBJECTS), 2) * 3.0)
    return m.eval()


@pytest.fixture
def identity_checkpoint(tmp_path):
    cfg = comanip.compose(["human=cvae", "human.subject_dim=2"])
    path = tmp_path / "h.pt"
    save_checkpoint(path, "human", identity_model().state_dict(),
                    {"config": fit_settings(cfg), "subjects": SUBJECTS})  # fmt: skip
    return path


def test_panel_k_and_new_people_from_the_subjects_spread():
    m = identity_model()
    learned = m.subjects.weight.detach()
    assert torch.equal(people(m, "panel", 5, 0), learned)
    assert torch.equal(people(m, "3", 5, 0), learned[3:4])
    new = people(m, "random", 20000, 0)
    assert new.shape == (20000, 2) and torch.equal(new, people(m, "random", 20000, 0))
    assert not torch.equal(new[:5], people(m, "random", 5, 1))  # another seed, other people
    # drawn from a normal fitted to the learned subjects: their mean and spread
    assert torch.allclose(new.mean(0), learned.mean(0), atol=0.1)
    assert torch.allclose(torch.cov(new.T), torch.cov(learned.T), rtol=0.1, atol=0.1)


def test_the_subject_scale_moves_every_person_from_the_average_one():
    m = identity_model()
    learned = m.subjects.weight.detach()
    mean = learned.mean(0)
    torch.testing.assert_close(people(m, "panel", 5, 0, scale=2.0), mean + 2 * (learned - mean))
    torch.testing.assert_close(people(m, "2", 5, 0, scale=0.5), mean + 0.5 * (learned[2:3] - mean))
    assert torch.allclose(people(m, "panel", 5, 0, scale=0.0), mean.expand_as(learned))
    # new people: the same draws, twice as far from the mean (their spread four times the variance)
    torch.testing.assert_close(people(m, "random", 50, 3, scale=2.0) - mean,
                               2 * (people(m, "random", 50, 3) - mean))  # fmt: skip
    with pytest.raises(ConfigError, match="human.subject_scale"):
        comanip.compose(["human=cvae", "human.subject_scale=-1"])


def test_new_people_within_the_panel_are_no_farther_out_than_its_farthest_subject():
    from comanip.humans.cvae import _radii

    m = identity_model()
    learned = m.subjects.weight.detach()
    L = torch.linalg.cholesky(torch.cov(learned.T) + 1e-6 * torch.eye(2))
    anywhere, inside = people(m, "random", 500, 0), people(m, "random", 500, 0, within=True)
    farthest = _radii(learned, L).max()

    def radius(p):  # in the normal's units, from the subjects' mean (not the draws')
        return torch.linalg.solve_triangular(L, (p - learned.mean(0)).T, upper=False).norm(dim=0)

    assert (radius(anywhere) > farthest).any() and (radius(inside) <= farthest + 1e-5).all()
    near = radius(anywhere) <= farthest  # those already inside are the same people
    torch.testing.assert_close(inside[near], anywhere[near])
    assert torch.equal(inside, people(m, "random", 500, 0, within=True))  # seeded


def test_one_subjects_new_people_are_that_subject():
    torch.manual_seed(0)
    one = CVAE(40, [8, 16], 5, 8, 32, n_subjects=1, subject_dim=2, condition_on_zone=True)
    drawn = people(one, "random", 5, seed=0)  # no spread to draw from: a finite copy
    torch.testing.assert_close(people(one, "random", 5, seed=0, within=True), drawn)
    assert torch.isfinite(drawn).all()
    torch.testing.assert_close(drawn, one.subjects.weight.detach().expand(5, 2), atol=1e-2,
                               rtol=0)  # fmt: skip


def test_a_population_gives_each_members_people_an_equal_share(identity_checkpoint):
    from comanip.humans.base import make_human

    cfg = comanip.compose(["human=population", f"human.checkpoint={identity_checkpoint}",
                           "human.people=4"])  # fmt: skip
    person = make_human(cfg, float(cfg.plant.dt))
    assert person.n_subjects == 12  # 4 learned people, 6 panel people: each a whole share


def test_who_without_identity_or_out_of_range_is_refused_naming_the_key():
    from tests.test_cvae import model  # the C-VAE without subject identity

    assert people(model(), "random", 5, 0) is None  # one average person
    with pytest.raises(ConfigError, match=r"human.subject.*subject_dim"):
        people(model(), "panel", 5, 0)
    with pytest.raises(ConfigError, match=r"human.subject: .*0-5, got 6"):
        people(identity_model(), "6", 5, 0)
    with pytest.raises(ConfigError, match="human.subject"):
        comanip.compose(["human=cvae", "human.subject=somebody"])


def _forces(cfg, subjects: list[int]) -> torch.Tensor:
    env = comanip.make_env(cfg, batch_size=len(subjects), record=True, prepare=True)
    td = env.reset(TensorDict({"subject": torch.tensor(subjects)}, batch_size=[len(subjects)]))
    for _ in range(5):
        td = env.step(td.set("action", torch.full((len(subjects),), 2)))["next"]
    return env.trace_arrays()["F_h"][:, :200]


def test_each_person_pushes_as_itself_in_the_env(identity_checkpoint):
    cfg = comanip.compose(["human=cvae", f"human.checkpoint={identity_checkpoint}",
                           "human.subject_dim=2", "human.subject=panel", "agent=fixed_nom",
                           "human.xi_0=0"])  # fmt: skip
    assert comanip.make_env(cfg, batch_size=2, prepare=True).human.n_subjects == len(SUBJECTS)
    F = _forces(cfg, [0, 0, 4])  # without latent noise a person is deterministic
    assert torch.isfinite(F).all()
    # (to a few ulps: on AVX2 kernels two rows of one batch can differ in their last bit)
    assert torch.allclose(F[0], F[1], rtol=4 * torch.finfo(F.dtype).eps, atol=0)
    assert not torch.allclose(F[0], F[2], atol=1e-3)
    new = comanip.compose([*cfg_overrides(identity_checkpoint), "human.people=7"])
    assert comanip.make_env(new, batch_size=2, prepare=True).human.n_subjects == 7


def cfg_overrides(path) -> list[str]:
    return ["human=cvae", f"human.checkpoint={path}", "human.subject_dim=2", "agent=fixed_nom"]


def test_identity_is_in_the_fit_key_and_whom_it_simulates_in_the_agents():
    base = comanip.compose(["human=cvae", "human.subject_dim=0"])  # the thesis' average person
    fitted = comanip.compose(["human=cvae"])  # the default: a 2-vector per subject
    panel = comanip.compose(["human=cvae", "human.subject_dim=2", "human.subject=panel"])

    def use(cfg):  # what an agent's key holds of its person (comanip.stages.resolve)
        return keys.section_key(cfg, "human", keys.USE)

    # identity keys the default person; at the old 0 the key leaves it out, as it was cached;
    # whom it simulates, only when set
    assert "subject_dim" not in fit_settings(base) and fit_settings(fitted)["subject_dim"] == 2
    assert "subject" not in use(base) and "subject" not in use(fitted)
    assert fit_settings(fitted) != fit_settings(base)
    assert fit_settings(panel) == fit_settings(fitted)  # the same fitted model ...
    assert use(panel) != use(fitted) and use(panel)["subject"] == "panel"  # ... other people


@pytest.mark.slow
def test_a_fit_learns_a_vector_per_subject_and_reports_the_spread(tmp_path):
    from comanip.artifacts.store import TrialStore
    from comanip.humans.cvae import build, load_cvae
    from comanip.stages import fit_human as F
    from comanip.stages.fit_human import COMPARED, data_cells, fit_model, subject_spread

    small = [f"paths.cache={tmp_path / 'cache'}", "source.sessions=1"]
    prepared = comanip.prepare(comanip.compose(["agent=fixed_nom", *small]))
    store = TrialStore.load(prepared.data.store)
    cfg = comanip.compose(["human=cvae", "human.subject_dim=2", "human.epochs=2",
                           "human.rollout_epochs=1", "human.rollout_batch=36", "human.people=4",
                           # identity alone: no adaptive trials (their estimator is not resolved)
                           "human.adaptive_trials=0", "human.rollout_gain=replay",
                           *small])  # fmt: skip
    fit_model(cfg, store, tmp_path / "h.pt", progress=False)
    model, manifest = load_cvae(tmp_path / "h.pt", cfg)
    assert manifest["subjects"] == sorted({t["subject"] for t in store.trials})
    torch.manual_seed(int(cfg.human.fit_seed))  # the fit's own start
    start = build(fit_settings(cfg), len(manifest["subjects"])).subjects.weight
    assert model.subjects.weight.shape == start.shape
    assert not torch.allclose(model.subjects.weight, start)  # the fit moved them
    used = comanip.prepare(comanip.compose([*cfg_overrides(tmp_path / "h.pt"), *small,
                                            "human.people=4"]))  # fmt: skip
    rows = subject_spread(used, tmp_path / "h.pt", store, data_cells(used, store), False)
    assert len(rows) == 6 and all(r["people_sim"] == 4 for r in rows)
    assert F.reported_spreads(rows) == F.panel_spreads(used, store)  # the data's, either way
    for r in rows:  # where the people part, beside the floor: the panel's from its trials
        cell = [t for t in data_cells(used, store)[(r["condition"], r["id"])]]
        for k in F.REACH_PHASES:
            assert r[f"{k}_between_sd_data"] == F._spread(cell, k, manifest["subjects"])[0]
            spread = r[f"{k}_between_sd_sim_mean"]  # none where the people never arrive
            assert spread >= 0.0 if r["movement_time_between_sd_sim"] >= 0 else spread != spread
    for k in COMPARED:
        assert all(f"{k}_between_sd_sim" in r and f"{k}_within_ok" in r for r in rows)
        for r in rows:  # four people: too few to draw panels of six from
            assert r[f"{k}_between_plausible"] is False
            assert all(v != v for v in r[f"{k}_between_range_sim"])


def _people_rows(means, trials: int, rng) -> list[dict]:
    """Rows of ``trials`` values per person around each person's mean (sd 0.1)."""
    return [{"subject": p, "F_ave": float(m + 0.1 * rng.standard_normal())}
            for p, m in enumerate(means) for _ in range(trials)]  # fmt: skip


def test_the_panel_range_holds_six_of_the_same_people_about_95_percent_of_the_time():
    import numpy as np

    from comanip.stages.fit_human import _spread, panel_range

    rng = np.random.default_rng(0)
    people = _people_rows(rng.standard_normal(60), 20, rng)  # a population of sd 1
    lo, hi = panel_range(people, "F_ave", list(range(60)), 6, seed=0)
    assert 0.2 < lo < 0.9 < 1.1 < hi < 2.0  # six means' sd scatters widely around 1
    inside = []
    for _ in range(300):  # panels of six drawn from the same population
        panel = _people_rows(rng.standard_normal(6), 20, rng)
        inside.append(lo <= _spread(panel, "F_ave", list(range(6)))[0] <= hi)
    assert 0.88 <= np.mean(inside) <= 0.99, np.mean(inside)
    wide = _people_rows(3.0 * rng.standard_normal(6), 20, rng)  # people three times as spread
    assert not lo <= _spread(wide, "F_ave", list(range(6)))[0] <= hi
    assert all(np.isnan(panel_range(people, "F_ave", list(range(6)), 6, seed=0)))  # too few


def test_the_redraw_range_holds_the_same_people_drawn_again_about_95_percent_of_the_time():
    """Six people with trials tight around their means: a narrow range, which another draw of
    the same people's trials falls in about 95 % of the time and people half as spread do
    not; one person with a few outlying trials widens it beyond 30 %."""
    import numpy as np

    from comanip.stages.fit_human import _spread, redraw_range

    rng = np.random.default_rng(1)
    means = rng.standard_normal(6)

    def rows(spread: float = 1.0) -> list[dict]:
        return _people_rows(spread * means, 20, rng)

    lo, hi = redraw_range(rows(), "F_ave", list(range(6)), seed=0)
    assert 0.85 < lo < 1.0 < hi < 1.15
    ref = _spread(rows(), "F_ave", list(range(6)))[0]
    inside = [lo <= _spread(rows(), "F_ave", list(range(6)))[0] / ref <= hi
              for _ in range(300)]  # fmt: skip
    assert 0.88 <= np.mean(inside) <= 1.0, np.mean(inside)
    assert not lo <= _spread(rows(0.5), "F_ave", list(range(6)))[0] / ref <= hi
    outlying = rows(0.1)  # people close together, one with three trials far out
    for r in [r for r in outlying if r["subject"] == 0][:3]:
        r["F_ave"] += 3.0
    lo, hi = redraw_range(outlying, "F_ave", list(range(6)), seed=0)
    assert lo < 0.7 and hi > 1.3
    assert all(np.isnan(redraw_range(outlying, "F_ave", [0], seed=0)))


def test_a_perfect_model_meets_the_floor_by_chance_less_often_where_trials_outlie():
    """Tight people in two cells: every redraw within 30 % in both; one cell with three
    outlying trials: the share of redraws within in every pair at once falls."""
    import numpy as np

    from comanip.stages.fit_human import floor_by_chance

    rng = np.random.default_rng(2)
    means = 10.0 + rng.standard_normal(6)

    def cell(outliers: int = 0) -> list[dict]:
        rows = [{"subject": p, "F_ave": float(m + 0.1 * rng.standard_normal()),
                 "movement_time": float(m + 0.1 * rng.standard_normal()),
                 "effort": float(m + 0.1 * rng.standard_normal())}
                for p, m in enumerate(means) for _ in range(20)]  # fmt: skip
        for r in [r for r in rows if r["subject"] == 0][:outliers]:
            r["movement_time"] += 30.0
        return rows

    tight = floor_by_chance({("min", 4): cell(), ("nom", 4): cell()}, seed=0)
    assert tight["pairs"] == 6 and tight["all_within"] == 1.0 and tight["mean_within"] == 6.0
    outlying = floor_by_chance({("min", 4): cell(), ("nom", 4): cell(outliers=3)}, seed=0)
    assert outlying["all_within"] < 0.9 and 5.0 <= outlying["mean_within"] < 6.0
    none = floor_by_chance({("min", 4): [r for r in cell() if r["subject"] == 0]}, seed=0)
    assert none["pairs"] == 0 and none["all_within"] != none["all_within"]  # NaN: nothing to draw
    assert set(none) == set(tight)


def test_the_expected_spread_is_the_mean_over_draws_of_the_sd_of_the_means():
    """Exact on values built draw by draw; on noisy people it estimates the sd one draw gives
    with a tenth of its variance over ten draws; NaN without two people or a whole draw."""
    import numpy as np

    from comanip.stages.fit_human import _spread, expected_spread

    # two draws of three episodes per person: means 0, 1, 2 in the first, 0, 3, 6 in the second
    rows = [{"subject": p, "F_ave": float(m)} for p in range(3)
            for m in [p] * 3 + [3 * p] * 3]  # fmt: skip
    assert expected_spread(rows, "F_ave", [0, 1, 2], 3) == pytest.approx((1.0 + 3.0) / 2)
    assert expected_spread(rows[:3] + rows[6:9] + rows[12:15], "F_ave", [0, 1, 2], 3) == 1.0
    rng = np.random.default_rng(3)
    means = rng.standard_normal(6)

    def noisy(draws: int) -> list[dict]:  # each person's draws in turn, sd 1 per episode
        return [{"subject": p, "F_ave": float(m + rng.standard_normal())}
                for p, m in enumerate(means) for _ in range(5 * draws)]  # fmt: skip

    one = [_spread(noisy(1), "F_ave", list(range(6)))[0] for _ in range(400)]
    ten = [expected_spread(noisy(10), "F_ave", list(range(6)), 5) for _ in range(400)]
    assert abs(np.mean(ten) - np.mean(one)) < 0.05 * np.mean(one)  # the same quantity
    assert np.var(ten) < 0.2 * np.var(one)  # measured ~10x more precisely
    assert np.isnan(expected_spread(rows, "F_ave", [0], 3))
    assert np.isnan(expected_spread(rows[:2], "F_ave", [0, 1], 3))  # no whole draw


def test_the_reach_phases_spread_is_the_models_mean_over_draws_against_the_panels(tmp_path):
    """Where people part: per phase, the model's sd of means averaged over its draws (as the
    floor's) beside the panel's sd of its subjects' means; drawn as a figure."""
    from comanip.reporting.human import fig_subject_phases
    from comanip.stages.fit_human import REACH_PHASES, _spread, phase_spreads

    # the model: two draws of two episodes per person (approach means 0, 1 then 0, 2)
    sim = [{"subject": p, **{k: float(m * (k == "approach_time")) for k in REACH_PHASES}}
           for p in range(2) for m in [p] * 2 + [2 * p] * 2]  # fmt: skip
    data = [{"subject": p, **{k: float(v) for k in REACH_PHASES}}
            for p, v in ((10, 0.1), (10, 0.3), (11, 0.5), (11, 0.9))]  # fmt: skip
    out = phase_spreads(sim, data, 2, [10, 11], 2)
    half = 2**-0.5  # the sd of two values a and b is |a - b| / sqrt 2
    assert out["approach_time_between_sd_sim_mean"] == pytest.approx((1 + 2) / 2 * half)
    assert out["transport_time_between_sd_sim_mean"] == 0.0  # the model's people alike there
    for k in REACH_PHASES:
        assert out[f"{k}_between_sd_data"] == pytest.approx(0.5 * half)
        assert out[f"{k}_between_sd_data"] == _spread(data, k, [10, 11])[0]
    rows = [{"condition": c, "id": 6, "people_sim": 2, **out} for c in ("min", "nom", "max")]
    assert fig_subject_phases(rows, REACH_PHASES, tmp_path / "f.png").stat().st_size > 10_000


def test_with_the_models_side_averaged_a_perfect_model_meets_the_floor_more_often():
    """The one-sided redraw ratios (the model averaged over draws, the panel one draw) spread
    less than two draws against each other, and the floor is met more often where trials
    outlie."""
    import numpy as np

    from comanip.stages.fit_human import floor_by_chance, redrawn_ratios

    rng = np.random.default_rng(4)
    rows = _people_rows(rng.standard_normal(6), 8, rng)
    for r in [r for r in rows if r["subject"] == 0][:2]:
        r["F_ave"] += 4.0
    people = list(range(6))
    two = redrawn_ratios(rows, "F_ave", people, np.random.default_rng(0))
    one = redrawn_ratios(rows, "F_ave", people, np.random.default_rng(0), one_side=True)
    assert np.std(np.log(one)) < 0.8 * np.std(np.log(two))
    cells = {("nom", 6): [{**r, "movement_time": r["F_ave"], "effort": r["F_ave"]} for r in rows]}
    both, single = floor_by_chance(cells, seed=0), floor_by_chance(cells, seed=0, one_side=True)
    assert single["all_within"] > both["all_within"] and single["pairs"] == both["pairs"] == 3


def test_the_spread_reference_counts_pairs_of_panels_within_the_band():
    from comanip.stages.fit_human import spread_reference

    spreads = {0: {"a": 1.0, "b": 1.0}, 100: {"a": 1.2, "b": 2.0}, 1000: {"a": 1.0, "b": 1.5}}
    ref = spread_reference({k: spreads[k] for k in (0, 100)}, 0, 100)
    assert ref == {"band": 0.3, "of": 2, "training_vs_heldout": 1}  # a within, b not
    ref = spread_reference(spreads, 0, 100)
    # ordered pairs, relative to the second: a within in all six; b only for 1000 against 100
    # (1.5 / 2 = 0.75), not for 100 against 1000 (2 / 1.5 = 1.33): the band is one-sided
    assert ref["panels"] == [0, 100, 1000] and ref["pairwise_range"] == [1, 2]
    assert ref["pairwise_mean"] == pytest.approx(7 / 6)
    # against the panels' root mean square (a 1.07, b 1.55): a within, b not (1 / 1.55)
    assert ref["training_vs_rms"] == 1


def test_reference_panels_are_synthetic_panels_clear_of_the_other_offsets():
    from comanip.stages.fit_human import reference_configs

    cfg = comanip.compose(["fidelity.reference_panels=3"])
    seeds = [int(c.panel.seed) for c in reference_configs(cfg)]
    assert seeds == [1000, 1001, 1002] and all(c.data.store == "auto"
                                               for c in reference_configs(cfg))  # fmt: skip
    assert reference_configs(comanip.compose([])) == []
    with pytest.raises(ConfigError, match="fidelity.reference_panels"):
        reference_configs(comanip.compose(["fidelity.reference_panels=2", "source=csv",
                                           "source.path=trials.csv"]))  # fmt: skip
    with pytest.raises(ConfigError, match="reference_panels"):
        comanip.prepare(comanip.compose(["fidelity.reference_panels=-1"]))


def test_the_between_subject_floor_is_well_posed_from_twelve_subjects(tmp_path):
    """A perfect model of the panel's subjects (their trials drawn again) meets the 30 % floor
    in all 18 cells at once in about half the redraws with six subjects (a few slow trials of
    one subject carry G_nom ID 6), and nearly always with twelve of the same synthetic people."""
    from comanip.stages.fit_human import data_cells, floor_by_chance
    from comanip.stages.resolve import resolve_store

    shares = {}
    for n, panel in ((6, "six_subjects"), (12, "twelve_subjects")):
        cfg = comanip.compose([f"panel={panel}", f"paths.cache={tmp_path}"])
        assert cfg.panel.n_subjects == n
        store = resolve_store(cfg, progress=False, say=lambda *_: None)
        chance = floor_by_chance(data_cells(cfg, store), seed=0)
        assert chance["pairs"] == 18
        shares[n] = chance["all_within"]
    assert shares[6] < 0.8 and shares[12] >= 0.95, shares


def _with_latents(m: CVAE) -> CVAE:
    """``m`` with a latent offset per subject (``human.identity_latent``), zero: the same person."""
    out = CVAE(40, [8, 16], 5, 8, 32, condition_on_id=True, condition_on_gain=True,
               n_subjects=len(SUBJECTS), subject_dim=2, condition_on_zone=True,
               subject_latent=True)  # fmt: skip
    missing = out.load_state_dict(m.state_dict(), strict=False).missing_keys
    assert missing == ["latents.weight"] and not out.latents.weight.any()
    return out.eval()


def test_latent_offsets_are_part_of_each_person_and_drawn_with_the_vectors():
    m = _with_latents(identity_model())
    rows = m.identity()
    assert rows.shape == (len(SUBJECTS), 2 + 8) and not rows[:, 2:].any()
    rows[:, 2:] = 0.5 * torch.randn(len(SUBJECTS), 8, generator=torch.Generator().manual_seed(0))
    m.set_identity(rows)
    assert torch.equal(m.identity(), rows) and torch.equal(people(m, "panel", 5, 0), rows)
    vectors, offsets = m.split(rows)
    assert torch.equal(vectors, m.subjects.weight) and torch.equal(offsets, m.latents.weight)
    new = people(m, "random", 20000, 0)  # new people: a vector and an offset, drawn jointly
    assert new.shape == (20000, 10)
    assert torch.allclose(new.mean(0), rows.mean(0), atol=0.1)
    assert torch.allclose(torch.cov(new.T), torch.cov(rows.T), rtol=0.1, atol=0.1)
    mean = rows.mean(0)  # the subject scale moves the offsets with the vectors
    torch.testing.assert_close(people(m, "panel", 5, 0, scale=2.0), mean + 2 * (rows - mean))


def test_a_latent_offset_moves_a_person_far_from_the_target_and_not_at_it():
    from comanip.humans.cvae import latent_shift

    offset = torch.ones(3, 8)
    shift = latent_shift(offset, torch.tensor([0.0, 0.01, 0.3]), 0.05)
    assert torch.equal(shift[0], torch.zeros(8))  # at the target every person is mu: it parks
    assert 0 < shift[1, 0] < 0.2 and shift[2, 0] > 0.99  # far away, the whole offset
    assert latent_shift(None, torch.zeros(3), 0.05) is None


def test_zero_offsets_are_the_fitted_person_and_an_offset_another_one(tmp_path):
    from comanip.humans.cvae import load_cvae

    plain, shifted = identity_model(), _with_latents(identity_model())
    searched = comanip.compose(["human=cvae", "human.subject_dim=2", "human.identity_steps=1",
                                "human.identity_latent=true"])  # fmt: skip
    paths = {"plain": tmp_path / "plain.pt", "zero": tmp_path / "zero.pt",
             "moved": tmp_path / "moved.pt"}  # fmt: skip
    save_checkpoint(paths["plain"], "human", plain.state_dict(),
                    {"config": fit_settings(comanip.compose(["human=cvae"])),
                     "subjects": SUBJECTS})  # fmt: skip
    save_checkpoint(paths["zero"], "human", shifted.state_dict(),
                    {"config": fit_settings(searched), "subjects": SUBJECTS})  # fmt: skip
    rows = shifted.identity()
    rows[4, 2:] = 1.0  # subject 4 alone moved
    shifted.set_identity(rows)
    save_checkpoint(paths["moved"], "human", shifted.state_dict(),
                    {"config": fit_settings(searched), "subjects": SUBJECTS})  # fmt: skip
    loaded, _ = load_cvae(paths["moved"], comanip.compose(["human=cvae"]))
    assert torch.equal(loaded.identity(), rows)  # the offsets travel in the checkpoint

    def forces(path):
        cfg = comanip.compose([*cfg_overrides(path), "human.subject=panel", "human.xi_0=0"])
        return _forces(cfg, [0, 4])

    F = {name: forces(path) for name, path in paths.items()}
    assert torch.equal(F["zero"], F["plain"])  # zero offsets: the same person, bit for bit
    assert torch.equal(F["moved"][0], F["plain"][0])  # ... and the others untouched
    assert not torch.allclose(F["moved"][1], F["plain"][1], atol=1e-3)
