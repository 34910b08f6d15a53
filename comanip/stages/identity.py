"""Identity calibration (ours, docs/models.md): the training subjects' vectors searched anew,
the decoder frozen, so that each simulated subject's means at the fixed gains (and, with
``human.identity_adaptive``, under the estimator's gains) match its own (``human.identity_steps``).

The fit learns identity from ticks (teacher forcing, then the closed loop's per-tick errors),
and a subject's level over whole trials is what those losses blur: the learned subjects come
out too close to one another in some cells and too far apart in others (docs/results.md).
Here each subject's vector is moved by a cross-entropy search on what the floor compares, its
trial means (F_ave, movement time, effort; with ``human.identity_parking`` also the
completion time) in every fixed-gain cell, in units of the panel's between-subject sd. The
search is derivative-free because movement time has no gradient.
With ``human.identity_target=spread`` the targets are each subject's differences from the
panel's mean, around the model's own (``spread_targets``): the floor compares spreads, and
the fit's level is left where it was. With ``human.identity_latent`` each subject's row also
holds its offset of the latent (``CVAE.identity``), searched with the vector in its own unit
(``units``).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numpy as np
import torch

from comanip.progress import Progress

# (vectors [N, dim], episodes per vector and cell, step) -> (means, variances of those means),
# each [N, cells, measures]
Evaluate = Callable[[torch.Tensor, int, int], tuple[np.ndarray, np.ndarray]]

ELITE_FRACTION = 0.25  # of a subject's candidates kept each step
SMOOTHING = 0.7  # how far a step moves the search's mean and sd towards its elites'
SD_START, SD_FLOOR = 0.5, 0.3  # the search's sd, in units of the subjects' own spread; the floor
# keeps it exploring: a search whose sd collapses early stops short of the far subjects


def squared_error(means: np.ndarray, variances: np.ndarray, targets: np.ndarray,
                  scale: np.ndarray) -> np.ndarray:  # fmt: skip
    """Each row's error against its subject's targets, summed over cells and measures in units
    of ``scale``: the squared gap less the variance of the simulated mean, so a vector whose
    episodes scatter more is not pulled towards the quieter average person by its noise (the
    expectation is the true gap). ``means``, ``variances`` [..., cells, measures]."""
    gap = (means - targets) ** 2 - variances
    return np.nansum(gap / scale**2, axis=(-2, -1))


def spread_targets(targets: np.ndarray, start_means: np.ndarray) -> np.ndarray:
    """``human.identity_target=spread``: each subject's targets [S, cells, measures] less the
    panel's mean over subjects, added to the mean of the starting vectors' simulated means
    (``start_means``, alike). The people are then asked to differ as the panel's do while their
    average stays where the fit put it: its level under gains the targets do not cover."""
    with warnings.catch_warnings():  # a measure a cell does not compare: NaN throughout
        warnings.simplefilter("ignore", RuntimeWarning)
        return targets - np.nanmean(targets, 0) + np.nanmean(start_means, 0)


def calibrate(start: torch.Tensor, targets: np.ndarray, scale: np.ndarray, evaluate: Evaluate,
              steps: int, candidates: int, episodes: int, seed: int, progress: bool = True,
              units: torch.Tensor | None = None) -> tuple[torch.Tensor, list[dict]]:  # fmt: skip
    """Each subject's vector (rows of ``start`` [S, dim]) searched for the one whose simulated
    cell means match ``targets`` [S, cells, measures] (``scale`` [cells, measures]: the panel's
    between-subject sd). Every step draws ``candidates`` vectors per subject around its
    search's mean (the mean itself among them, measured again), simulates each ``episodes``
    times per cell, and moves the mean and sd towards the best quarter. ``units`` [dim]: the
    search's scale per coordinate (None: the subjects' spread in ``start``). Returns the searched
    means and, per step, the summed error of the means (``error``) and of the best
    candidates (``best``)."""
    S, dim = start.shape
    gen = torch.Generator().manual_seed(seed)
    if units is None:
        units = start.std(0) if S > 1 else torch.ones(dim)  # one subject: its own units
    spread = units.clamp_min(1e-3)
    mean = start.clone()
    sd = SD_START * spread.expand(S, dim).clone()
    keep = max(2, round(ELITE_FRACTION * candidates))
    history = []
    for step in Progress(range(steps), desc="identity", disable=None if progress else True):
        noise = torch.randn(S, candidates - 1, dim, generator=gen)
        z = torch.cat([mean[:, None], mean[:, None] + sd[:, None] * noise], 1)  # [S, P, dim]
        means, variances = evaluate(z.reshape(S * candidates, dim), episodes, step)
        err = squared_error(means.reshape(S, candidates, *means.shape[1:]),
                            variances.reshape(S, candidates, *variances.shape[1:]),
                            targets[:, None], scale)  # fmt: skip
        elite = torch.as_tensor(np.argsort(err, axis=1)[:, :keep])
        chosen = torch.gather(z, 1, elite[..., None].expand(-1, -1, dim))
        mean = (1 - SMOOTHING) * mean + SMOOTHING * chosen.mean(1)
        sd = (1 - SMOOTHING) * sd + SMOOTHING * chosen.std(1).maximum(SD_FLOOR * spread)
        history.append({"step": step, "error": float(err[:, 0].sum()),
                        "best": float(err.min(1).sum())})  # fmt: skip
    return mean, history
