"""Fit the intent estimator: ``python -m comanip.fit_intent [split=trials|subject]``.

Labels every tick of the store's trials (thesis section 3.2), splits by trial (75/25, so no
trial has samples on both sides) or leaves one subject out, fits the MLP of Table 3.1 with
Adam and an L2 penalty, and writes into the run dir ``intent_metrics.json`` (accuracy, macro
F1, per-class precision/recall/F1, confusion counts, the split, how far the intent leads the
motion), ``fig4_3_confusion.png``, ``fig4_4_trial.png`` and the checkpoint ``intent.pt`` (also
copied into the cache, where ``intent.checkpoint=auto`` finds it).

Early stopping: a tenth of the *training* trials is held back as a validation set; training
stops when its loss has not improved for ``intent.patience`` epochs and the best weights are
kept. The reported metrics are on the held-out split, which training never sees.
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torch import nn

from comanip.artifacts.checkpoints import save_checkpoint
from comanip.artifacts.store import DataError, TrialStore
from comanip.config import validate
from comanip.intent.estimator import (
    CLASSES,
    DECELERATE,
    IntentNet,
    cache_path,
    fit_settings,
    phase_labels,
    windows,
)
from comanip.progress import Progress
from comanip.reporting.intent import fig_confusion, fig_trial
from comanip.utils import EarlyStopping, seed_everything, write_json

log = logging.getLogger(__name__)
VALIDATION_FRACTION = 0.1  # of the training trials, for early stopping


# --------------------------------------------------------------------------- data
def split_trials(store: TrialStore, split: DictConfig, seed: int) -> tuple[list[int], list[int]]:
    """(train, held-out) trial indices: by trial, or one subject out."""
    n = len(store)
    if split.kind == "subject":
        label = str(split.holdout_subject)
        subjects = sorted({t["subject_label"] for t in store.trials})
        if label not in subjects:
            raise DataError(f"split.holdout_subject: {label!r} is not one of {subjects}")
        test = [i for i, t in enumerate(store.trials) if t["subject_label"] == label]
        train = [i for i in range(n) if i not in set(test)]
        return train, test
    order = torch.randperm(n, generator=torch.Generator().manual_seed(seed)).tolist()
    cut = int(round(split.train_fraction * n))
    return sorted(order[:cut]), sorted(order[cut:])


def trial_xy(store: TrialStore, i: int, cfg: DictConfig) -> tuple[np.ndarray, np.ndarray]:
    a = store.trial(i)
    smooth = max(1, int(round(cfg.intent.peak_smoothing / float(store.manifest["dt"]))))
    y = phase_labels(a["v"], a["F_h"], cfg.intent.threshold, smooth)
    return windows(a["v"], a["F_h"], int(cfg.intent.window)), y


def dataset(
    store: TrialStore, idx: list[int], cfg: DictConfig
) -> tuple[torch.Tensor, torch.Tensor]:
    xs, ys = zip(*(trial_xy(store, i, cfg) for i in idx), strict=True)
    return torch.from_numpy(np.concatenate(xs)), torch.from_numpy(np.concatenate(ys))


# --------------------------------------------------------------------------- training
def train(
    cfg: DictConfig,
    X: torch.Tensor,
    y: torch.Tensor,
    X_val: torch.Tensor,
    y_val: torch.Tensor,
    progress: bool = True,
) -> tuple[IntentNet, list[dict]]:
    ic = cfg.intent
    torch.manual_seed(int(ic.fit_seed))
    net = IntentNet(int(ic.window), list(ic.hidden), float(ic.leaky_slope))
    net.mean.copy_(X.mean(dim=(0, 1)))
    net.std.copy_(X.std(dim=(0, 1)).clamp_min(1e-6))
    opt = torch.optim.Adam(net.parameters(), lr=float(ic.lr))
    ce = nn.CrossEntropyLoss()
    gen = torch.Generator().manual_seed(int(ic.fit_seed))
    stopper, history = EarlyStopping(int(ic.patience)), []
    bar = Progress(
        range(int(ic.epochs)), desc="fit intent", disable=None if progress else True, leave=False
    )
    for epoch in bar:
        net.train()
        perm = torch.randperm(len(X), generator=gen)
        total = 0.0
        for start in range(0, len(X), int(ic.batch)):
            b = perm[start : start + int(ic.batch)]
            loss = ce(net(X[b]), y[b])
            if ic.l2 > 0:
                loss = loss + float(ic.l2) * sum((w * w).sum() for w in net.weights())
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(b)
        val_loss, val_acc = _val(net, ce, X_val, y_val)
        history.append({"epoch": epoch, "loss": total / len(X), "val_loss": val_loss,
                        "val_accuracy": val_acc})  # fmt: skip
        bar.set_postfix(loss=f"{total / len(X):.3f}", val=f"{val_loss:.3f}", acc=f"{val_acc:.3f}")
        if stopper.step(val_loss, net):
            break
    bar.close()
    stopper.restore(net)
    return net.eval(), history


@torch.no_grad()
def _val(net, ce, X, y) -> tuple[float, float]:
    net.eval()
    logits = predict_logits(net, X)
    return float(ce(logits, y)), float((logits.argmax(-1) == y).float().mean())


@torch.no_grad()
def predict_logits(net: IntentNet, X: torch.Tensor, chunk: int = 65536) -> torch.Tensor:
    return torch.cat([net(X[i : i + chunk]) for i in range(0, len(X), chunk)])


# --------------------------------------------------------------------------- reporting
def classification_report(y_true: np.ndarray, y_pred: np.ndarray) -> dict:
    k = len(CLASSES)
    confusion = np.zeros((k, k), dtype=np.int64)
    np.add.at(confusion, (y_true, y_pred), 1)
    per_class = {}
    for c, name in enumerate(CLASSES):
        tp = confusion[c, c]
        precision = tp / confusion[:, c].sum() if confusion[:, c].sum() else 0.0
        recall = tp / confusion[c, :].sum() if confusion[c, :].sum() else 0.0
        f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
        per_class[name] = {"precision": float(precision), "recall": float(recall),
                           "f1": float(f1), "support": int(confusion[c, :].sum())}  # fmt: skip
    return {
        "accuracy": float(np.trace(confusion) / confusion.sum()),
        "f1_macro": float(np.mean([v["f1"] for v in per_class.values()])),
        "per_class": per_class,
        "confusion": confusion.tolist(),
        "confusion_labels": list(CLASSES),
    }


@torch.no_grad()
def trial_probs(net: IntentNet, store: TrialStore, i: int, cfg: DictConfig) -> np.ndarray:
    X, _ = trial_xy(store, i, cfg)
    return torch.softmax(predict_logits(net, torch.from_numpy(X)), -1).numpy()


def lead_times(net: IntentNet, store: TrialStore, idx: list[int], cfg: DictConfig) -> dict:
    """How long before the velocity peak P(decelerate) first exceeds 0.5, per trial."""
    dt = float(store.manifest["dt"])
    leads = []
    for i in idx:
        p = trial_probs(net, store, i, cfg)[:, DECELERATE]
        v = store.trial(i)["v"]
        above = np.flatnonzero(p > 0.5)
        if above.size:
            leads.append((int(np.argmax(v)) - int(above[0])) * dt)
    leads_a = np.array(leads)
    return {
        "trials": len(leads),
        "median_s": float(np.median(leads_a)) if leads else float("nan"),
        "fraction_before_peak": float(np.mean(leads_a > 0)) if leads else float("nan"),
        "definition": "t(velocity peak) - t(P(decelerate) first > 0.5); > 0: intent leads",
    }


def fit_and_report(
    cfg: DictConfig,
    store: TrialStore,
    out_dir: Path | None,
    cache_to: Path | None = None,
    progress: bool = True,
) -> dict:
    """Fit on the store, measure on the held-out split, write the checkpoint (and report)."""
    seed = int(cfg.intent.fit_seed)
    train_idx, test_idx = split_trials(store, cfg.split, seed)
    fit_idx, val_idx = _validation_split(train_idx, seed)
    X, y = dataset(store, fit_idx, cfg)
    X_val, y_val = dataset(store, val_idx, cfg)
    net, history = train(cfg, X, y, X_val, y_val, progress=progress)
    X_test, y_test = dataset(store, test_idx, cfg)
    pred = predict_logits(net, X_test).argmax(-1).numpy()
    report = classification_report(y_test.numpy(), pred)
    report["split"] = {
        **OmegaConf.to_container(cfg.split, resolve=True),
        "train_trials": len(fit_idx), "validation_trials": len(val_idx),
        "heldout_trials": len(test_idx), "heldout_samples": int(len(y_test)),
    }  # fmt: skip
    report["lead"] = lead_times(net, store, test_idx, cfg)
    report["epochs_run"] = len(history)
    report["data_hash"] = store.data_hash
    manifest = {
        "config": fit_settings(cfg),
        "data_hash": store.data_hash,
        "store": str(store.path),
        "normalizer": {"mean": net.mean.tolist(), "std": net.std.tolist()},
        "heldout_accuracy": report["accuracy"],
    }
    targets = [p for p in (cache_to, out_dir / "intent.pt" if out_dir else None) if p]
    first = save_checkpoint(targets[0], "intent", net.state_dict(), manifest)
    for extra in targets[1:]:
        extra.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(first, extra)
    if out_dir is not None:
        out_dir = Path(out_dir)
        write_json(out_dir / "intent_metrics.json", report)
        write_json(out_dir / "intent_history.json", {"history": history})
        fig_confusion(report, out_dir / "fig4_3_confusion.png")
        nominal = [i for i in test_idx if store.trials[i]["condition"] == "nom"] or test_idx
        i, a = nominal[0], store.trial(nominal[0])
        row = store.trials[i]
        fig_trial(a["t"], a["F_h"], a["v"], trial_probs(net, store, i, cfg), CLASSES,
                  f"trial {i}: subject {row['subject_label']}, G_{row['condition']}, "
                  f"ID {row['id']}", out_dir / "fig4_4_trial.png")  # fmt: skip
    return report


def _validation_split(train_idx: list[int], seed: int) -> tuple[list[int], list[int]]:
    gen = torch.Generator().manual_seed(seed + 1)
    order = [train_idx[i] for i in torch.randperm(len(train_idx), generator=gen).tolist()]
    k = max(1, int(round(VALIDATION_FRACTION * len(order))))
    return sorted(order[k:]), sorted(order[:k])


def run(cfg: DictConfig, run_dir: Path) -> dict:
    validate(cfg)
    seed_everything(int(cfg.seed))
    store = TrialStore.load(cfg.data.store)  # prepared: an explicit path
    cache_to = cache_path(cfg, store.data_hash) if cfg.intent.checkpoint == "auto" else None
    report = fit_and_report(cfg, store, Path(run_dir), cache_to=cache_to)
    pc = report["per_class"]
    print(f"held-out ({cfg.split.kind}): accuracy {100 * report['accuracy']:.1f} %, "
          f"macro F1 {report['f1_macro']:.3f}; " + ", ".join(
              f"{k} F1 {v['f1']:.3f}" for k, v in pc.items()))  # fmt: skip
    print(f"intent leads the velocity peak by {report['lead']['median_s']:.2f} s (median)")
    log.info("wrote %s", Path(run_dir) / "intent_metrics.json")
    return report
