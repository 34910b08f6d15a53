"""Intent labels, the estimator module, fitting it, and the ANN-only controller."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from tensordict import TensorDict

import comanip
from comanip.artifacts.checkpoints import CheckpointError, save_checkpoint
from comanip.collect import run as collect
from comanip.episodes.rollout import measure, run_episodes
from comanip.intent.estimator import (
    ACCELERATE,
    DECELERATE,
    NO_CHANGE,
    IntentEstimator,
    IntentNet,
    fit_settings,
    load_intent_net,
    phase_labels,
    windows,
)
from comanip.stages.fit_intent import classification_report, fit_and_report, split_trials
from comanip.stages.fit_intent import run as fit_intent

A, D_, N = ACCELERATE, DECELERATE, NO_CHANGE


# ------------------------------------------------------------------ labels
def test_labels_on_a_handmade_trace():
    v = np.array([0.0, 0.01, 0.02, 0.05, 0.10, 0.12, 0.08, 0.03, 0.01, 0.0, 0.0])
    F = np.array([0.0, 5.0, 10.0, 20.0, 15.0, 5.0, -5.0, -3.0, 0.0, 0.0, 0.0])
    labels = phase_labels(v, F, threshold=0.015)
    # moving from tick 2; force peak at tick 3; below the threshold again at tick 8
    assert labels.tolist() == [N, N, A, D_, D_, D_, D_, D_, N, N, N]


def test_labels_threshold_is_a_parameter():
    v = np.array([0.0, 0.02, 0.05, 0.03, 0.0])
    F = np.array([1.0, 2.0, 3.0, 1.0, 0.0])
    assert phase_labels(v, F, threshold=0.04).tolist() == [N, N, D_, N, N]
    assert phase_labels(v, F, threshold=0.015).tolist() == [N, A, D_, D_, N]


def test_labels_when_still_and_when_never_stopping():
    assert (phase_labels(np.zeros(5), np.ones(5)) == N).all()
    v = np.array([0.0, 0.02, 0.03, 0.04])
    assert phase_labels(v, np.array([0.0, 1.0, 3.0, 2.0])).tolist() == [N, A, D_, D_]


def test_peak_smoothing_ignores_a_noise_spike():
    v = np.concatenate([np.zeros(5), np.full(30, 0.1), np.zeros(5)])
    F = np.concatenate([np.zeros(5), np.linspace(0, 10, 20), np.linspace(10, 0, 10), np.zeros(5)])
    F[7] = 12.0  # a one-tick spike early in the push
    assert np.argmax(phase_labels(v, F, smoothing_ticks=1) == D_) == 7
    assert np.argmax(phase_labels(v, F, smoothing_ticks=5) == D_) > 20


def test_windows_end_at_each_tick_with_rest_before():
    v, F = np.arange(5.0), 10 + np.arange(5.0)
    w = windows(v, F, 3)
    assert w.shape == (5, 3, 2)
    assert w[0].tolist() == [[0, 0], [0, 0], [0, 10]]
    assert w[4].tolist() == [[2, 12], [3, 13], [4, 14]]


# ------------------------------------------------------------------ the module
def test_estimator_is_a_tensordict_module():
    est = IntentEstimator(IntentNet(40, [50] * 5, 0.01))
    td = TensorDict({"intent_window": torch.randn(7, 40, 2)}, [7])
    est(td)
    assert td["intent_probs"].shape == (7, 3)
    assert torch.allclose(td["intent_probs"].sum(-1), torch.ones(7))
    K = td["intent_probs"][:, 0] - td["intent_probs"][:, 1]
    assert torch.allclose(td["K_HII"], K) and td["K_HII"].abs().max() <= 1


def test_table_3_1_defaults():
    cfg = comanip.compose([])
    assert list(cfg.intent.hidden) == [50] * 5 and cfg.intent.window == 40
    assert cfg.intent.leaky_slope == 0.01 and cfg.intent.l2 == 0.001
    assert cfg.intent.batch == 1000 and cfg.intent.epochs == 1000


def test_classification_report_by_hand():
    r = classification_report(np.array([0, 0, 1, 2, 2]), np.array([0, 1, 1, 2, 0]))
    assert r["confusion"] == [[1, 1, 0], [0, 1, 0], [1, 0, 1]]
    assert r["accuracy"] == pytest.approx(0.6)
    assert r["per_class"]["accelerate"]["precision"] == pytest.approx(0.5)
    assert r["per_class"]["decelerate"]["recall"] == pytest.approx(1.0)


# ------------------------------------------------------------------ fitting (small store)
@pytest.fixture(scope="module")
def small_store(tmp_path_factory):
    out = tmp_path_factory.mktemp("intent") / "trials"
    return collect(comanip.compose([f"data.store={out}", "source.sessions=2"]))


def small_cfg(store, *extra):
    return comanip.compose([f"data.store={store.path}", "intent.epochs=3", *extra])


def test_splits_never_share_a_trial(small_store):
    cfg = small_cfg(small_store)
    train, test = split_trials(small_store, cfg.split, 0)
    assert not set(train) & set(test)
    assert len(test) == round(0.25 * len(small_store))
    cfg = small_cfg(small_store, "split=subject", "split.holdout_subject=2")
    train, test = split_trials(small_store, cfg.split, 0)
    assert {small_store.trials[i]["subject"] for i in test} == {2}
    assert 2 not in {small_store.trials[i]["subject"] for i in train}


def test_fit_intent_writes_its_report(small_store, tmp_path):
    cfg = small_cfg(small_store, f"paths.cache={tmp_path / 'cache'}", "intent.checkpoint=auto")
    report = fit_intent(cfg, tmp_path)
    saved = json.loads((tmp_path / "intent_metrics.json").read_text())
    for key in ("accuracy", "f1_macro", "per_class", "confusion", "split", "lead"):
        assert key in saved
    assert saved["split"]["kind"] == "trials"
    assert sum(map(sum, saved["confusion"])) == saved["split"]["heldout_samples"]
    assert report["accuracy"] > 0.5  # three epochs already beat chance clearly
    for fig in ("fig4_3_confusion.png", "fig4_4_trial.png"):
        assert (tmp_path / fig).stat().st_size > 5000
    net, manifest = load_intent_net(tmp_path / "intent.pt", cfg)
    assert manifest["data_hash"] == small_store.data_hash
    assert manifest["config"] == fit_settings(cfg)
    assert torch.all(net.std > 0) and manifest["normalizer"]["mean"] == net.mean.tolist()
    cached = list((tmp_path / "cache" / "intent").glob("intent-*.pt"))
    assert len(cached) == 1  # and intent.checkpoint=auto finds it


def test_checkpoint_of_another_window_is_refused(small_store, tmp_path):
    cfg = small_cfg(small_store)
    net = IntentNet(40, [8], 0.01)
    save_checkpoint(tmp_path / "i.pt", "intent", net.state_dict(), {"config": fit_settings(cfg)})
    with pytest.raises(CheckpointError, match="window"):
        load_intent_net(tmp_path / "i.pt", small_cfg(small_store, "intent.window=20"))


def test_agent_ann_runs_through_the_evaluator(small_store, tmp_path):
    cfg = small_cfg(small_store)
    fit_and_report(cfg, small_store, out_dir=tmp_path, progress=False)
    ann = comanip.prepare(comanip.compose(
        ["agent=ann", f"intent.checkpoint={tmp_path / 'intent.pt'}", "id=4"]
    ))
    assert ann.intent.kind == "ann"
    eps = run_episodes(ann, 6, seed=0)
    G = np.concatenate([eps.trace(i, "G_H") for i in range(eps.count)])
    assert G.min() >= ann.plant.G_min - 1e-6 and G.max() <= ann.plant.G_max + 1e-6
    assert np.ptp(eps.trace(0, "G_H")) > 0.1  # the gain adapts
    assert np.abs(eps.trace(0, "K_HII")).max() > 0.1


# ------------------------------------------------------------------ on the default store (slow)
@pytest.fixture(scope="module")
def default_store(tmp_path_factory):
    return collect(comanip.compose([f"data.store={tmp_path_factory.mktemp('d') / 'trials'}"]))


@pytest.mark.slow
def test_heldout_accuracy_by_trials(default_store, tmp_path):
    cfg = comanip.compose([f"data.store={default_store.path}"])
    report = fit_and_report(cfg, default_store, out_dir=tmp_path, progress=False)
    assert report["accuracy"] >= 0.93
    assert report["f1_macro"] >= 0.92
    assert report["lead"]["median_s"] > 0  # P(decelerate) > 0.5 before the velocity peak
    ann = comanip.prepare(comanip.compose(["agent=ann",
                                           f"intent.checkpoint={tmp_path / 'intent.pt'}"]))
    nominal = comanip.prepare(comanip.compose(["agent=fixed_nom"]))
    for fitts_id in (4, 6):
        a_cfg = comanip.prepare(comanip.compose([*_ov(ann), f"id={fitts_id}"]))
        n_cfg = comanip.prepare(comanip.compose(["agent=fixed_nom", f"id={fitts_id}"]))
        a = measure(ann, run_episodes(a_cfg, 60, seed=1))
        n = measure(nominal, run_episodes(n_cfg, 60, seed=1))
        assert np.mean([e["gain_shape"] for e in a]) >= 0.8  # Fig. 2.2 on most episodes
        assert np.mean([e["effort"] for e in a]) < np.mean([e["effort"] for e in n])
        assert np.mean([e["success"] for e in a]) >= 0.9


def _ov(cfg):
    return ["agent=ann", f"intent.checkpoint={cfg.intent.checkpoint}"]


@pytest.mark.slow
def test_heldout_accuracy_leave_one_subject_out(default_store, tmp_path):
    cfg = comanip.compose([f"data.store={default_store.path}", "split=subject"])
    report = fit_and_report(cfg, default_store, out_dir=None, cache_to=tmp_path / "i.pt",
                            progress=False)  # fmt: skip
    assert report["accuracy"] >= 0.90
