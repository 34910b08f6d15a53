"""Identity calibration (comanip.stages.identity): the search, its error, and the fit's step."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import torch

import comanip
from comanip.config import ConfigError
from comanip.stages.identity import calibrate, spread_gap, spread_targets, squared_error

CELLS, MEASURES, DIM = 6, 3, 3


def _people(seed: int):
    """A known person map: vectors -> cell means through a fixed smooth nonlinearity, with the
    simulated means' noise shrinking with the episodes (sd 0.1 an episode)."""
    gen = torch.Generator().manual_seed(seed)
    W = torch.randn(CELLS * MEASURES, DIM, generator=gen)
    noise = np.random.default_rng(seed)

    def exact(v: torch.Tensor) -> np.ndarray:
        return torch.tanh(0.5 * v @ W.T).reshape(len(v), CELLS, MEASURES).double().numpy()

    def evaluate(v: torch.Tensor, episodes: int, step: int):
        var = np.full((len(v), CELLS, MEASURES), 0.1**2 / episodes)
        return exact(v) + noise.normal(0, np.sqrt(var)), var

    return exact, evaluate


def test_the_search_finds_each_subjects_vector_from_its_cell_means():
    exact, evaluate = _people(0)
    truth = torch.randn(5, DIM, generator=torch.Generator().manual_seed(1))
    targets = exact(truth)
    scale = targets.std(0, ddof=1)
    start = truth.mean(0) + 0.3 * (truth - truth.mean(0))  # compressed towards the average
    before = squared_error(exact(start), 0.0, targets, scale)
    found, history = calibrate(start, targets, scale, evaluate, steps=25, candidates=12,
                               episodes=8, seed=0, progress=False)  # fmt: skip
    after = squared_error(exact(found), 0.0, targets, scale)
    assert len(history) == 25 and all(np.isfinite(h["error"]) for h in history)
    assert after.sum() < 0.05 * before.sum()
    assert (after < before).all()  # every subject, not the sum alone
    # the spread between subjects comes back with them (what the floor compares)
    ratio = exact(found).std(0, ddof=1) / scale
    assert np.all(np.abs(ratio - 1) < 0.3)


def test_a_coordinate_that_starts_at_zero_for_everyone_is_searched_in_its_own_units():
    """The latent offsets (``human.identity_latent``) start at zero for every subject: no
    spread to take the search's unit from, so the search is given it (``units``)."""
    exact, evaluate = _people(2)
    truth = torch.randn(5, DIM, generator=torch.Generator().manual_seed(3))
    targets = exact(truth)
    scale = targets.std(0, ddof=1)
    start = truth.clone()
    start[:, -1] = 0.0  # the last coordinate unknown, the same for all
    before = squared_error(exact(start), 0.0, targets, scale).sum()
    run = {"targets": targets, "scale": scale, "evaluate": evaluate, "steps": 20,
           "candidates": 12, "episodes": 8, "seed": 0, "progress": False}
    units = start.std(0)
    units[-1] = 1.0
    found, _ = calibrate(start, units=units, **run)
    stuck, _ = calibrate(start, **run)  # its unit taken from a spread of zero: it barely moves
    assert squared_error(exact(found), 0.0, targets, scale).sum() < 0.2 * before
    assert (stuck[:, -1].abs() < 0.05).all() and found[:, -1].std() > 0.3
    torch.testing.assert_close(found[:, -1], truth[:, -1], atol=0.25, rtol=0)


def test_spread_targets_keep_the_models_level_and_the_panels_differences():
    """``identity_target=spread``: a model whose people all push too hard (a bias the vectors
    could only hide by moving every person) is asked to spread them as the panel's around its
    own average; matched on level instead, the search moves that average."""
    exact, evaluate = _people(4)
    bias = 0.2

    def biased(v: torch.Tensor, episodes: int, step: int):
        means, var = evaluate(v, episodes, step)
        return means + bias, var

    truth = torch.randn(6, DIM, generator=torch.Generator().manual_seed(5))
    panel = exact(truth)
    panel[:, 0, 1] = np.nan  # a measure a cell does not compare stays unmatched
    start = truth.mean(0) + 0.3 * (truth - truth.mean(0))  # too close together
    level = exact(start) + bias
    targets = spread_targets(panel, level)
    kept = np.isfinite(panel[0])
    assert np.isnan(targets[:, 0, 1]).all()
    assert np.allclose(targets.mean(0)[kept], level.mean(0)[kept])
    assert np.allclose(targets - targets.mean(0), panel - panel.mean(0), equal_nan=True)
    scale = np.nanstd(panel, 0, ddof=1)

    def search(goal):
        found, _ = calibrate(start, goal, scale, biased, steps=25, candidates=12, episodes=8,
                             seed=0, progress=False)  # fmt: skip
        mine = exact(found) + bias
        return np.std(mine, 0, ddof=1)[kept] / scale[kept], (mine - level).mean(0)[kept]

    ratio, shift = search(targets)
    assert np.all(np.abs(ratio - 1) < 0.3)  # the panel's spread ...
    assert np.median(np.abs(shift) / scale[kept]) < 0.3  # ... around the model's average
    _, moved = search(panel)
    assert np.median(np.abs(moved) / scale[kept]) > 2 * np.median(np.abs(shift) / scale[kept])


def test_the_spread_gap_is_the_log_ratio_of_the_swapped_subjects_sd():
    """Candidate p of subject s is scored on the subjects' sd with s at p and the others at
    their means (candidate 0), less the simulated means' noise, against the panel's."""
    rng = np.random.default_rng(0)
    S, P = 5, 4
    means = rng.normal(0, 1, (S, P, CELLS, MEASURES))
    variances = rng.uniform(0, 0.05, (S, P, CELLS, MEASURES))
    scale = rng.uniform(0.5, 1.5, (CELLS, MEASURES))
    gap = spread_gap(means, variances, scale)
    for s, p in ((0, 0), (2, 3), (4, 1)):
        rows, noise = means[:, 0].copy(), variances[:, 0].copy()
        rows[s], noise[s] = means[s, p], variances[s, p]
        var = rows.var(0, ddof=1) - noise.mean(0)
        expected = (0.5 * np.log(np.maximum(var, 1e-4 * scale**2) / scale**2)) ** 2
        assert gap[s, p] == pytest.approx(expected.sum())
    assert np.allclose(gap[:, 0], gap[0, 0])  # every subject at its mean: one spread


def test_the_spread_term_widens_a_cell_the_means_alone_leave_compressed():
    """A panel more spread in one cell (1.4x) than the person's map lets its subjects be where
    the other cells fit: matched on their means alone, the subjects' sd there stays short
    (about 0.73 of the panel's); with the spread term it comes closer, the other cells kept.
    The map's other cells bound how far (0.80 at weight 30, 0.81 at 100)."""
    exact, evaluate = _people(6)
    truth = torch.randn(6, DIM, generator=torch.Generator().manual_seed(7))
    targets = exact(truth)
    cell = targets[:, 0, 0]
    targets[:, 0, 0] = cell.mean() + 1.4 * (cell - cell.mean())
    scale = targets.std(0, ddof=1)
    start = truth.mean(0) + 0.3 * (truth - truth.mean(0))
    ratios = {}
    for weight in (0.0, 30.0):
        found, history = calibrate(start, targets, scale, evaluate, steps=25, candidates=12,
                                   episodes=8, seed=0, progress=False,
                                   spread_weight=weight)  # fmt: skip
        ratios[weight] = exact(found).std(0, ddof=1) / scale
        assert ("spread" in history[-1]) == (weight > 0)
    assert ratios[0.0][0, 0] < 0.8
    assert ratios[30.0][0, 0] > ratios[0.0][0, 0] + 0.03
    others = np.ones((CELLS, MEASURES), bool)
    others[0, 0] = False
    assert np.median(np.abs(ratios[30.0][others] - 1)) < 0.1


def test_the_search_is_seeded():
    exact, _ = _people(2)
    truth = torch.randn(4, DIM, generator=torch.Generator().manual_seed(3))
    targets = exact(truth)
    runs = [calibrate(torch.zeros(4, DIM) + 0.1 * truth, targets, targets.std(0, ddof=1),
                      _people(2)[1], steps=3, candidates=4, episodes=2, seed=5,
                      progress=False)[0] for _ in range(2)]  # fmt: skip
    assert torch.equal(runs[0], runs[1])


def test_the_error_does_not_reward_a_quieter_person():
    """The squared gap of a noisy mean overstates the true gap by the mean's variance; less that
    variance, a person at the target scores ~0 however noisy, and a quiet one beside it that is
    off scores worse."""
    rng = np.random.default_rng(0)
    target, scale = np.zeros((1, CELLS, MEASURES)), np.ones((CELLS, MEASURES))
    noisy_var, quiet_var, off = 0.5, 0.01, 0.3
    draws = 4000
    noisy = rng.normal(0, np.sqrt(noisy_var), (draws, CELLS, MEASURES))
    quiet = off + rng.normal(0, np.sqrt(quiet_var), (draws, CELLS, MEASURES))
    raw = [squared_error(x, 0.0, target, scale).mean() for x in (noisy, quiet)]
    fair = [squared_error(x, v, target, scale).mean()
            for x, v in ((noisy, noisy_var), (quiet, quiet_var))]  # fmt: skip
    assert raw[0] > raw[1]  # the raw error prefers the quiet, wrong person
    assert fair[0] < fair[1]  # less the variance it prefers the right one
    assert abs(fair[0]) < 0.05 * CELLS * MEASURES * noisy_var


# a small fit, and trials cut at 8 s: an untrained person seldom parks, and every candidate's
# episode would otherwise run the whole 15 s
BASE = ["human=cvae", "source.sessions=1", "human.epochs=1", "human.rollout_epochs=0",
        "human.adaptive_trials=0", "human.recovery_trials=0", "human.rollout_gain=replay",
        "task.time_limit=8"]


@pytest.fixture(scope="module")
def small(tmp_path_factory, intent_checkpoint):
    """A one-session store of the six panel subjects, its reward scalers (the env scores its
    episodes) and an estimator, resolved as a command resolves them."""
    from comanip.stages.resolve import prepare, resolve_store

    cache = tmp_path_factory.mktemp("cache")
    given = [*BASE, f"paths.cache={cache}", f"intent.checkpoint={intent_checkpoint}"]
    cfg = prepare(comanip.compose(given), skip=("human", "intent", "agent"), say=lambda *_: None)
    store = resolve_store(cfg, progress=False, say=lambda *_: None)
    return [*given, f"reward.scalers={cfg.reward.scalers}"], store


@pytest.fixture(scope="module")
def plain(small):
    """The small store's fit without a search: the decoder a search leaves as it is."""
    from comanip.stages.fit_human import fit_model

    given, store = small
    return fit_model(comanip.compose(given), store, progress=False)[0]


def test_the_search_compares_fixed_gain_trials_and_the_panel_under_adaptive_gains(small):
    from comanip.episodes.analysis import trial_metrics
    from comanip.stages.fit_human import FLOORS, IDENTITY_MEASURES, identity_targets, split

    given, store = small
    cfg = comanip.compose([*given, "human.identity_steps=1"])
    fixed = [i for i, t in enumerate(store.trials) if t["condition"] in ("min", "nom", "max")]
    train, _ = split(fixed, 0.8, 0)
    index = {s: k for k, s in enumerate(sorted({t["subject"] for t in store.trials}))}
    cells, targets, scale = identity_targets(cfg, store, train, index)
    assert cells[:6] == [(g, i) for i in (4, 6) for g in ("min", "nom", "max")]
    assert cells[6:] == [(c, i) for i in (4, 6) for c in ("ann", "random")]
    used = {"fixed": {"F_ave", "movement_time", "effort"}, "adaptive": set(FLOORS)}
    for j, (kind, _) in enumerate(cells):
        mine = used["fixed" if kind in ("min", "nom", "max") else "adaptive"]
        for m, name in enumerate(IDENTITY_MEASURES):
            # (a subject with no training trial in a cell has no target there)
            assert np.isfinite(targets[:, j, m]).sum() >= (5 if name in mine else 0), (kind, name)
            assert np.isfinite(targets[:, j, m]).any() == (name in mine), (kind, name)
            assert (scale[j, m] > 0) == (name in mine)  # the subjects differ where compared
    assert targets.shape == (6, 10, len(IDENTITY_MEASURES))
    fixed_only = comanip.compose([*given, "human.identity_steps=1",
                                  "human.identity_adaptive=false"])  # fmt: skip
    assert identity_targets(fixed_only, store, train, index)[0] == cells[:6]
    # with parking: each subject's mean completion time at the fixed gains joins, nothing else
    parking = comanip.compose([*given, "human.identity_steps=1", "human.identity_adaptive=false",
                               "human.identity_parking=true"])  # fmt: skip
    _, plain, _ = identity_targets(fixed_only, store, train, index)
    _, parked, scale = identity_targets(parking, store, train, index)
    col = IDENTITY_MEASURES.index("completion_time")
    assert np.isnan(plain[..., col]).all() and (scale[:, col] > 0).all()
    per = [t for t in trial_metrics(store, cfg) if t["trial"] in set(train)]
    for subject, k in index.items():  # (a subject without a training trial there: none)
        mine = [t["completion_time"] for t in per
                if (t["subject"], t["condition"], t["id"]) == (subject, "min", 4)]  # fmt: skip
        np.testing.assert_allclose(parked[k, 0, col], np.mean(mine) if mine else np.nan)
    assert np.array_equal(np.delete(parked, col, 2), np.delete(plain, col, 2), equal_nan=True)


def test_the_fit_calibrates_the_subjects_and_leaves_nothing_in_the_cache(small, plain, tmp_path):
    from comanip.config import derive
    from comanip.humans.cvae import build, fit_settings
    from comanip.stages.fit_human import (
        IDENTITY_MEASURES,
        as_panel,
        calibrate_identity,
        cell_means,
        fit_model,
        split,
    )

    given, store = small
    steps = ["human.identity_steps=2", "human.identity_candidates=4", "human.identity_episodes=2"]
    out = tmp_path / "human" / "calibrated.pt"
    out.parent.mkdir()
    model, metrics = fit_model(comanip.compose([*given, *steps]), store, cache_to=out,
                               progress=False)  # fmt: skip
    assert [h["step"] for h in metrics["identity_history"]] == [0, 1]
    assert all(np.isfinite(h["error"]) and h["best"] <= h["error"]
               for h in metrics["identity_history"])  # fmt: skip
    moved = model.subjects.weight.detach()
    assert not torch.equal(moved, plain.subjects.weight.detach())  # the vectors were searched
    # ... and nothing else: the decoder is the one the closed loop left
    same = {k: v for k, v in model.state_dict().items() if k != "subjects.weight"}
    assert all(torch.equal(v, plain.state_dict()[k]) for k, v in same.items())
    assert sorted(p.name for p in out.parent.iterdir()) == ["calibrated.json", "calibrated.pt"]
    # what a candidate is measured on at a fixed gain: its completion time only with parking
    done = IDENTITY_MEASURES.index("completion_time")
    for parking in (False, True):
        cfg = comanip.compose([*given, *steps, f"human.identity_parking={parking}"])
        human = as_panel(cfg).human
        human.checkpoint = str(out)
        sim_cfg = derive(cfg, human=human)
        means, _ = cell_means(sim_cfg, [("max", 4)], [0, 1], 2, 0, cfg.intent)
        reached = means[..., IDENTITY_MEASURES.index("movement_time")]
        assert np.isfinite(means[..., done]).all() == parking and np.isfinite(reached).all()
        assert not parking or (means[..., done] >= reached).all()
    # common random numbers: the people of a group take one draw an episode (two vectors
    # alike then measure alike), each group its own draws
    shared, _ = cell_means(sim_cfg, [("max", 4)], [0, 0, 1, 1], 3, 0, cfg.intent, [0, 0, 1, 1])
    fresh, _ = cell_means(sim_cfg, [("max", 4)], [0, 0, 1, 1], 3, 0, cfg.intent)
    assert np.array_equal(shared[0], shared[1], equal_nan=True)
    assert np.array_equal(shared[2], shared[3], equal_nan=True)
    assert not np.array_equal(shared[0], shared[2], equal_nan=True)
    assert not np.array_equal(fresh[0], fresh[1], equal_nan=True)
    # matched on spread, with a latent offset per subject (the search alone, on the plain fit
    # given its zero offsets): the start measured first, then the same search on shifted
    # targets over the vectors and the offsets
    spread_cfg = comanip.compose([*given, *steps, "human.identity_target=spread",
                                  "human.identity_adaptive=false",  # the fixed-gain cells: quick
                                  "human.identity_latent=true"])  # fmt: skip
    spread = build(fit_settings(spread_cfg), 6)
    assert spread.load_state_dict(plain.state_dict(), strict=False).missing_keys == [
        "latents.weight"]  # fmt: skip
    fixed = [i for i, t in enumerate(store.trials) if t["condition"] in ("min", "nom", "max")]
    index = {s: k for k, s in enumerate(sorted({t["subject"] for t in store.trials}))}
    history = calibrate_identity(spread_cfg,
                                 spread, store, split(fixed, 0.8, 0)[0], index, tmp_path,
                                 progress=False)  # fmt: skip
    assert len(history) == 2 and all(np.isfinite(h["error"]) for h in history)
    assert not torch.equal(spread.subjects.weight, plain.subjects.weight)
    assert not torch.equal(spread.subjects.weight, moved)  # other targets, another search
    offsets = spread.latents.weight.detach()
    assert offsets.abs().min() > 0 and offsets.std() < 1  # searched, in its unit's range
    decoder = {k: v for k, v in spread.state_dict().items() if k in same}
    assert all(torch.equal(v, plain.state_dict()[k]) for k, v in decoder.items())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["human"]  # its scratch removed


def test_a_round_trains_the_decoder_where_the_search_left_the_people_then_searches_again(
        small, plain):  # fmt: skip
    from comanip.stages.fit_human import fit_model

    given, store = small
    search = ["human.identity_steps=1", "human.identity_candidates=4",
              "human.identity_episodes=2", "human.identity_adaptive=false"]  # fmt: skip
    rounds = [*search, "human.identity_rounds=1", "human.identity_round_epochs=1",
              "human.identity_round_steps=1", "human.identity_round_episodes=2",
              "human.identity_round_spread_weight=100"]  # fmt: skip
    model, metrics = fit_model(comanip.compose([*given, *rounds]), store, progress=False)
    # the search, the round's, and the round's again at its own spread weight
    assert [(h.get("round", 0), h["step"], h.get("spread_weight")) for h in
            metrics["identity_history"]] == [(0, 0, None), (1, 0, None), (1, 0, 100.0)]
    assert [h["round"] for h in metrics["rollout_history"]] == [1]  # (the fit's own: none)
    # the search alone leaves the decoder as the fit did (the test above): the round trains it
    before, after = plain.state_dict(), model.state_dict()
    decoder = [k for k in after if k.startswith("decoder.")]
    assert any(not torch.equal(after[k], before[k]) for k in decoder)
    assert not torch.equal(after["subjects.weight"], before["subjects.weight"])  # and searched
    # the data's normalization is the fit's: a round changes the person, not its units
    assert torch.equal(after["mean"], before["mean"]) and torch.equal(after["std"], before["std"])


FEW_EPISODES = ["fidelity.episodes=4", "fidelity.adaptive_episodes=2",
                "fidelity.recovery_episodes=2"]  # fmt: skip


@pytest.fixture(scope="module")
def restarted(small, tmp_path_factory):
    """Two restarts of a small searched person in one cache, kept by their spread gap and by
    the training panel's floors: (the search's overrides, the two kept checkpoints, what each
    said). The restarts are fitted once, for the first; the second only judges them."""
    from comanip.stages.resolve import prepare

    given, store = small
    cache = tmp_path_factory.mktemp("restarts")
    search = [*given, f"paths.cache={cache}", f"data.store={store.path}", *FEW_EPISODES,
              "human.identity_steps=1", "human.identity_candidates=4", "human.identity_episodes=2",
              "human.identity_adaptive=false", "human.identity_spread_weight=1"]  # fmt: skip
    kept, said = {}, {}
    for choice in ("spread", "floors"):
        said[choice] = []
        ready = prepare(comanip.compose([*search, "human.restarts=1", "human.restart_stride=7",
                                         f"human.restart_choice={choice}"]), skip=("agent",),
                        say=said[choice].append)  # fmt: skip
        kept[choice] = Path(ready.human.checkpoint)
    return search, kept, said


def test_restarts_keep_the_fit_whose_search_left_the_spread_nearest_the_panels(restarted):
    from comanip.artifacts.checkpoints import load_checkpoint
    from comanip.stages.fit_human import cached_metrics, restart_gap
    from comanip.stages.resolve import prepare

    search, kept, said = restarted
    kept, said = kept["spread"], said["spread"]
    # each restart is the plain fit at its seed: resolving that one fits nothing more
    plain = [Path(prepare(comanip.compose([*search, f"human.fit_seed={seed}"]), skip=("agent",),
                          say=said.append).human.checkpoint) for seed in (0, 7)]  # fmt: skip
    assert sum("fitting" in line for line in said) == 3  # the two restarts, then the set
    assert {kept, *plain} <= set(kept.parent.glob("*.pt"))
    metrics = cached_metrics(kept)
    gaps = [restart_gap(cached_metrics(p)) for p in plain]
    rows = [(r["fit_seed"], r["spread_gap"]) for r in metrics["restarts"]]
    assert rows == [(0, gaps[0]), (7, gaps[1])]
    assert all("floors_missed" not in r for r in metrics["restarts"])  # not judged on them
    assert gaps[0] != gaps[1] and metrics["kept_restart"] == int(np.argmin(gaps))
    state, manifest = load_checkpoint(kept, "human")
    best, _ = load_checkpoint(plain[metrics["kept_restart"]], "human")
    assert all(torch.equal(v, best[k]) for k, v in state.items()) and state.keys() == best.keys()
    assert manifest["kept_restart"] == metrics["kept_restart"]
    other, _ = load_checkpoint(plain[1 - metrics["kept_restart"]], "human")
    assert not torch.equal(other["subjects.weight"], best["subjects.weight"])  # two fits
    # the gap is the last search's: its last steps' mean
    history = [{"step": 0, "spread": 9.0}, {"step": 0, "spread": 4.0, "round": 1},
               {"step": 1, "spread": 2.0, "round": 1}]  # fmt: skip
    assert restart_gap({"identity_history": history}) == 3.0


def test_restarts_judged_on_the_floors_keep_the_fit_missing_fewest(restarted):
    from comanip.artifacts.checkpoints import load_checkpoint
    from comanip.stages.fit_human import cached_metrics

    _, kept, said = restarted
    assert kept["floors"] != kept["spread"]  # another choice, cached apart
    metrics = cached_metrics(kept["floors"])
    rows = metrics["restarts"]
    assert [r["fit_seed"] for r in rows] == [0, 7]
    # the same two fits: their gaps as the spread choice found them, nothing fitted again
    assert [r["spread_gap"] for r in rows] == [
        r["spread_gap"] for r in cached_metrics(kept["spread"])["restarts"]]
    assert sum("fitting" in line for line in said["floors"]) == 1  # only the set
    assert all(isinstance(r["floors_missed"], list) for r in rows)
    best = min(rows, key=lambda r: (len(r["floors_missed"]), r["spread_gap"]))
    assert metrics["kept_restart"] == best["restart"]
    assert load_checkpoint(kept["floors"], "human")[1]["restarts"] == rows
    assert any("judging the 2 restarts on the training panel's fidelity floors" in line
               for line in said["floors"])  # fmt: skip
    assert any(f"kept restart {best['restart']}" in line and "fewest training-panel floors"
               in line for line in said["floors"])  # fmt: skip


@pytest.mark.slow
def test_the_training_floors_are_the_reports_training_panel_misses(small, tmp_path):
    """What a restart is judged on is what the report finds on the training panel: the same
    episodes, the fixed gains' floors and orderings, the adaptive gains', recovery."""
    from comanip.stages import fidelity
    from comanip.stages.fit_human import COMPARED, fidelity_report, fit_model, training_floors

    given, store = small
    cfg = comanip.compose([*given, f"data.store={store.path}", *FEW_EPISODES])
    checkpoint = tmp_path / "person.pt"
    fit_model(cfg, store, cache_to=checkpoint, progress=False)  # the plain fit, saved
    cfg.human.checkpoint = str(checkpoint)
    missed = training_floors(cfg, checkpoint, store, progress=False)
    fixed = fidelity_report(cfg, checkpoint, store, tmp_path / "report", 4, progress=False)
    adaptive = fidelity.report(cfg, progress=False)
    expected = sum(not c[f"{k}_within_20pct"] for c in fixed["cells"] for k in COMPARED)
    expected += sum(c["success_sim"] < 0.9 for c in fixed["cells"])
    expected += sum(o["sim"] != o["data"] for o in fixed["orderings"].values())
    training = [r for r in adaptive["cells"] if r["panel"] == "training"]
    expected += sum(not r[k]["within"] for r in training for k in (*fidelity.FLOORS, "success"))
    expected += sum(not r["within"] for r in adaptive["recovery"])
    assert len(missed) == expected > 0  # a one-epoch person misses some: the names say which
    assert all(isinstance(m, str) and m for m in missed)
    cells = [f"G_{c['condition']} ID {c['id']} {k} " for c in fixed["cells"] for k in COMPARED
             if not c[f"{k}_within_20pct"]]  # fmt: skip
    at_fixed_gains = [m for m in missed if m.startswith("G_") and m.split(" ")[3] in COMPARED]
    assert at_fixed_gains == [next(m for m in missed if m.startswith(c)) for c in cells]


@pytest.mark.slow
def test_each_restart_is_judged_on_its_own_fits_floors(restarted, small):
    """The misses recorded for a restart are its plain fit's, judged alone."""
    from comanip.stages.fit_human import cached_metrics, training_floors
    from comanip.stages.resolve import prepare

    search, kept, _ = restarted
    for r in cached_metrics(kept["floors"])["restarts"]:
        alone = prepare(comanip.compose([*search, f"human.fit_seed={r['fit_seed']}"]),
                        skip=("agent",), say=lambda *_: None)  # fmt: skip
        assert r["floors_missed"] == training_floors(alone, Path(alone.human.checkpoint),
                                                     small[1], progress=False)  # fmt: skip


def test_a_restart_without_its_search_history_is_refused_and_nothing_is_written(tmp_path):
    from comanip.artifacts.checkpoints import CheckpointError
    from comanip.stages.fit_human import keep_restart

    old = tmp_path / "old.pt"
    old.with_suffix(".json").write_text('{"val_recon_rmse_N": 3.0}')  # metrics of long ago
    with pytest.raises(CheckpointError, match="no search history"):
        keep_restart(comanip.compose(["human=cvae_spread", "human.restarts=1"]), None,
                     [(0, old), (1000, old)], tmp_path / "kept.pt")  # fmt: skip
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.json"]


def test_a_rounds_settings_reach_its_closed_loop_and_its_searches():
    from comanip.stages.fit_human import APART_SEED, ROUND_SEED, pulled_apart, round_config

    base = ["human=cvae_spread", "human.identity_rounds=2", "human.fit_seed=7"]
    cfg = comanip.compose([*base, "human.identity_round_roughness_weight=0.3",
                           "human.identity_round_spread_weight=100"])  # fmt: skip
    again = round_config(cfg, 1)
    h = again.human
    assert (h.rollout_epochs, h.identity_steps, h.identity_episodes) == (4, 8, 16)
    assert h.rollout_roughness_weight == 0.3 and h.identity_spread_weight == 30
    assert h.fit_seed == 7 + ROUND_SEED + 1
    harder = pulled_apart(again, cfg, 1).human
    assert harder.identity_spread_weight == 100 and harder.fit_seed == 7 + APART_SEED + 1
    assert harder.rollout_roughness_weight == 0.3 and harder.identity_steps == 8
    # unset, the round's closed loop keeps the fit's roughness weight
    plain = comanip.compose(base)
    assert round_config(plain, 0).human.rollout_roughness_weight == 1.0
    assert cfg.human.rollout_roughness_weight == 1.0  # and the fit's own is left as it was


def test_with_common_noise_each_subjects_candidates_share_their_draws(small, plain, tmp_path,
                                                                     monkeypatch):  # fmt: skip
    """``human.identity_common_noise``: the search measures each subject's candidates on one
    group of draws, and its start (one vector a subject) on a group each; off, no groups."""
    from comanip.stages import fit_human
    from comanip.stages.fit_human import calibrate_identity, split

    given, store = small
    seen = []
    measured = fit_human.cell_means

    def recording(*args):
        seen.append(args[6] if len(args) > 6 else None)
        return measured(*args)

    monkeypatch.setattr(fit_human, "cell_means", recording)
    fixed = [i for i, t in enumerate(store.trials) if t["condition"] in ("min", "nom", "max")]
    index = {s: k for k, s in enumerate(sorted({t["subject"] for t in store.trials}))}
    steps = ["human.identity_steps=1", "human.identity_candidates=4", "human.identity_episodes=2",
             "human.identity_adaptive=false", "human.identity_target=spread"]  # fmt: skip
    for common in (True, False):
        cfg = comanip.compose([*given, *steps, f"human.identity_common_noise={common}"])
        model = copy.deepcopy(plain)
        calibrate_identity(cfg, model, store, split(fixed, 0.8, 0)[0], index, tmp_path,
                           progress=False)  # fmt: skip
    start, step, *_ = seen
    assert start == list(range(6)) and step == [k // 4 for k in range(24)]
    assert seen[2:] == [None, None]


def test_the_search_simulates_the_vectors_as_learned_whatever_the_scale_of_their_use(
        small, plain, tmp_path):  # fmt: skip
    """``human.subject_scale`` is a use of the fitted person, not in its key: a search run
    with it set finds the vectors it finds at the default, so one cached fit serves both."""
    from comanip.humans.cvae import cache_path
    from comanip.stages.fit_human import calibrate_identity, split

    given, store = small
    fixed = [i for i, t in enumerate(store.trials) if t["condition"] in ("min", "nom", "max")]
    index = {s: k for k, s in enumerate(sorted({t["subject"] for t in store.trials}))}
    steps = ["human.identity_steps=1", "human.identity_candidates=4", "human.identity_episodes=2",
             "human.identity_adaptive=false", "human.identity_target=spread"]  # fmt: skip
    found = {}
    for scale in (1.0, 0.5):
        cfg = comanip.compose([*given, *steps, f"human.subject_scale={scale}"])
        found[scale] = (cache_path(cfg, "d"), copy.deepcopy(plain))
        calibrate_identity(cfg, found[scale][1], store, split(fixed, 0.8, 0)[0], index,
                           tmp_path, progress=False)  # fmt: skip
    assert found[1.0][0] == found[0.5][0]  # the same cached fit ...
    assert torch.equal(found[1.0][1].identity(), found[0.5][1].identity())  # ... the same fit
    assert not torch.equal(found[1.0][1].identity(), plain.identity())  # (it did search)


def test_frozen_identity_holds_the_people_while_the_decoder_learns():
    from comanip.humans.cvae import build, fit_settings
    from comanip.stages.fit_human import frozen_identity

    model = build(fit_settings(comanip.compose(["human=cvae", "human.identity_steps=1",
                                                "human.identity_latent=true"])), 3)  # fmt: skip
    params = dict(model.named_parameters())
    with frozen_identity(model):
        assert not params["subjects.weight"].requires_grad
        assert not params["latents.weight"].requires_grad
        assert all(p.requires_grad for k, p in params.items() if k.startswith("decoder."))
    assert all(p.requires_grad for p in model.parameters())  # given back after
    with pytest.raises(RuntimeError), frozen_identity(model):
        raise RuntimeError  # ... also when the training fails
    assert all(p.requires_grad for p in model.parameters())


def test_a_person_of_one_subject_cannot_be_calibrated(tmp_path):
    from comanip.stages.fit_human import calibrate_identity

    cfg = comanip.compose(["human=cvae", "human.identity_steps=1"])
    with pytest.raises(ConfigError, match="two or more"):
        calibrate_identity(cfg, None, None, [], {"0": 0}, tmp_path, progress=False)
