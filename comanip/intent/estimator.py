"""Human intent (thesis sections 2.2, 3.2): accelerate, decelerate or no change, and K_HII.

* :func:`phase_labels` labels a trial as the thesis does: *accelerate* from the first tick with
  v above the threshold until F_h reaches its peak, *decelerate* from there until v falls back
  below the threshold, *no change* elsewhere.
* :class:`IntentNet` is the MLP of Table 3.1 over the last ``window`` ticks of (v, F_h), with the
  input normalizer fitted on the training split stored as buffers.
* :class:`IntentEstimator` wraps it as a TensorDict module: ``intent_window`` ->
  ``intent_probs`` and ``K_HII = P(accelerate) - P(decelerate)``. ``NoIntent`` gives 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from comanip.artifacts.checkpoints import (
    CheckpointError,
    check_matches,
    load_checkpoint,
    resolved,
)
from comanip.artifacts.keys import digest, section_key
from comanip.config import NOT_IN_KEY, component, require, require_positive, schema

CLASSES = ("accelerate", "decelerate", "no_change")
ACCELERATE, DECELERATE, NO_CHANGE = 0, 1, 2
CHANNELS = ("v", "F_h")
# what a checkpoint's network shape and inputs depend on; a mismatch is an error on load
SHAPE_KEYS = ("window", "hidden", "leaky_slope")


# --------------------------------------------------------------------------- labels
def phase_labels(
    v: np.ndarray, F_h: np.ndarray, threshold: float = 0.015, smoothing_ticks: int = 1
) -> np.ndarray:
    """Per-tick class (ACCELERATE, DECELERATE, NO_CHANGE) of one trial.

    The force peak is searched between the movement onset and the first time v falls back
    below the threshold, on F_h smoothed by a centred moving average of ``smoothing_ticks``
    (a noisy force plateau would otherwise put the peak anywhere on it).
    """
    v = np.asarray(v, dtype=np.float64)
    labels = np.full(v.shape, NO_CHANGE, dtype=np.int64)
    moving = np.flatnonzero(v > threshold)
    if moving.size == 0:
        return labels
    onset = int(moving[0])
    below = np.flatnonzero(v[onset:] < threshold)
    stop = onset + int(below[0]) if below.size else len(v)
    F = np.asarray(F_h, dtype=np.float64)
    if smoothing_ticks > 1:
        F = np.convolve(F, np.ones(smoothing_ticks) / smoothing_ticks, mode="same")
    peak = onset + int(np.argmax(F[onset:stop]))
    after = np.flatnonzero(v[peak:] < threshold)
    end = peak + int(after[0]) if after.size else len(v)
    labels[onset:peak] = ACCELERATE
    labels[peak:end] = DECELERATE
    return labels


def windows(v: np.ndarray, F_h: np.ndarray, window: int) -> np.ndarray:
    """``[T, window, 2]``: for every tick, the last ``window`` ticks of (v, F_h) up to and
    including it; before the trial the cart was at rest (zeros)."""
    x = np.stack([v, F_h], axis=1).astype(np.float32)
    padded = np.concatenate([np.zeros((window - 1, 2), np.float32), x])
    idx = np.arange(len(v))[:, None] + np.arange(window)[None, :]
    return padded[idx]


# --------------------------------------------------------------------------- the network
class IntentNet(nn.Module):
    """MLP over a flattened window, with the input normalizer stored as buffers."""

    def __init__(self, window: int, hidden: list[int], leaky_slope: float = 0.01):
        super().__init__()
        layers: list[nn.Module] = []
        width = window * len(CHANNELS)
        for h in hidden:
            layers += [nn.Linear(width, h), nn.LeakyReLU(leaky_slope, inplace=True)]
            width = h
        layers.append(nn.Linear(width, len(CLASSES)))
        self.mlp = nn.Sequential(*layers)
        self.window = window
        self.register_buffer("mean", torch.zeros(len(CHANNELS)))
        self.register_buffer("std", torch.ones(len(CHANNELS)))
        for m in self.mlp:
            if isinstance(m, nn.Linear):  # Keras' "random normal" initializer, as in the thesis
                nn.init.normal_(m.weight, 0.0, 0.05)
                nn.init.zeros_(m.bias)

    def forward(self, window: torch.Tensor) -> torch.Tensor:
        """``[..., window, 2]`` -> logits ``[..., 3]``. Normalized over the flattened window
        with the statistics tiled (the same values as broadcasting over the axis of 2, faster
        every tick)."""
        ticks = window.shape[-2]
        z = (window.flatten(-2) - self.mean.repeat(ticks)) / self.std.repeat(ticks)
        return self.mlp(z)

    def weights(self) -> list[torch.Tensor]:
        return [m.weight for m in self.mlp if isinstance(m, nn.Linear)]


class IntentEstimator(TensorDictModuleBase):
    """``intent_window`` [..., window, 2] -> ``intent_probs`` [..., 3], ``K_HII`` [...]."""

    in_keys = ["intent_window"]
    out_keys = ["intent_probs", "K_HII"]
    needs_window = True

    def __init__(self, net: IntentNet):
        super().__init__()
        self.net = net.eval()
        self.window = net.window

    @torch.no_grad()
    def forward(self, td: TensorDictBase) -> TensorDictBase:
        probs = torch.softmax(self.net(td["intent_window"]), dim=-1)
        td["intent_probs"] = probs
        td["K_HII"] = probs[..., ACCELERATE] - probs[..., DECELERATE]
        return td


class NoIntent(TensorDictModuleBase):
    """K_HII = 0 and uniform class probabilities."""

    in_keys = ["v"]
    out_keys = ["K_HII", "intent_probs"]
    needs_window = False

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        v = td["v"]
        td["K_HII"] = torch.zeros_like(v)
        td["intent_probs"] = torch.full(v.shape + (3,), 1.0 / 3.0, dtype=v.dtype)
        return td


# --------------------------------------------------------------------------- checkpoints
def fit_settings(cfg: DictConfig) -> dict:
    """Everything about the intent fit that changes the resulting network (its key fields)."""
    return section_key(cfg, "intent") | {"split": section_key(cfg, "split")}


def cache_path(cfg: DictConfig, data_hash: str) -> Path:
    key = digest({"data": data_hash, "fit": fit_settings(cfg)})
    return Path(cfg.paths.cache) / "intent" / f"intent-{key}.pt"


def load_intent_net(path: str | Path, cfg: DictConfig | None = None) -> tuple[IntentNet, dict]:
    state, manifest = load_checkpoint(path, "intent")
    conf = manifest["config"]
    if cfg is not None:
        check_matches("intent", manifest, {"window": int(cfg.intent.window)})
    net = IntentNet(conf["window"], list(conf["hidden"]), conf["leaky_slope"])
    try:
        net.load_state_dict(state)
    except RuntimeError as err:
        raise CheckpointError(
            f"intent checkpoint {path} does not fit its own config: {err}"
        ) from None
    return net.eval(), manifest


# --------------------------------------------------------------------------- schemas
@schema("intent", "ann")
@dataclass
class IntentConfig:
    """The intent estimator (thesis Table 3.1) and how it is labelled and fitted."""

    kind: str = field(default="ann", metadata=NOT_IN_KEY)
    window: int = 40  # ticks of (v, F_h) the estimator reads
    # auto: the cache (fitted on demand); or a path
    checkpoint: str = field(default="auto", metadata=NOT_IN_KEY)
    # labels (thesis section 3.2)
    threshold: float = 0.015  # m/s: moving once v exceeds it
    peak_smoothing: float = 0.1  # s moving average on F_h before finding its peak
    # network and fit (Table 3.1)
    hidden: list[int] = field(default_factory=lambda: [50, 50, 50, 50, 50])
    leaky_slope: float = 0.01
    l2: float = 0.001  # on the weights, as a Keras kernel regularizer: l2 * sum(w^2)
    lr: float = 0.001
    batch: int = 1000
    epochs: int = 1000
    patience: int = 20  # early stopping on validation loss; 0 = off
    fit_seed: int = 0

    def validate(self) -> None:
        kind = type(self).kind
        require(self.kind == kind, "kind", f"must be '{kind}' for this schema")
        require(self.window >= 1, "window", "must be >= 1")
        require(self.threshold > 0, "threshold", "must be > 0")
        require(self.peak_smoothing >= 0, "peak_smoothing", "must be >= 0")
        require(len(self.hidden) >= 1 and min(self.hidden) >= 1, "hidden", "layer sizes >= 1")
        require(self.l2 >= 0, "l2", "must be >= 0")
        require_positive(self, "lr", "batch", "epochs")
        require(self.patience >= 0, "patience", "must be >= 0")

    def build(self, cfg: DictConfig) -> TensorDictModuleBase:
        """The MLP from ``intent.checkpoint``, which must be a path (resolved at the top)."""
        net, _ = load_intent_net(resolved(self.checkpoint, "intent.checkpoint"), cfg)
        return IntentEstimator(net)


@schema("intent", "none")
@dataclass
class NoIntentConfig(IntentConfig):
    """No estimator: K_HII = 0, so an adaptive schedule holds G_nom (the fit settings stay, as
    ``window`` still shapes what the protocol records)."""

    kind: str = field(default="none", metadata=NOT_IN_KEY)

    def build(self, cfg: DictConfig) -> TensorDictModuleBase:
        return NoIntent()


def switched_on(intent: DictConfig) -> DictConfig:
    """The estimator of these settings (an ``intent=none`` section's fit settings and
    checkpoint kept) as an ``intent=ann`` section."""
    fields = {k: v for k, v in OmegaConf.to_container(intent).items() if k != "kind"}
    return OmegaConf.merge(OmegaConf.structured(IntentConfig), fields)


def make_intent(cfg: DictConfig) -> TensorDictModuleBase:
    """The configured estimator, built by the schema of the composed ``intent`` option."""
    return component(cfg, "intent").build(cfg)
