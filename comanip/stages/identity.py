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
(``units``). With ``human.identity_spread_weight`` each candidate is also scored on the
subjects' spread per cell against the panel's (``spread_gap``): the floor's own quantity.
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


def spread_gap(means: np.ndarray, variances: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Each candidate's squared log gap between the subjects' spread and the panel's, summed
    over cells and measures: for subject ``s`` and candidate ``p`` the sd over subjects of the
    cell means with subject ``s`` at candidate ``p`` and every other subject at its search's
    mean (candidate 0), the variance of the simulated means taken out (what the floor
    compares, noise-free in expectation). ``means``, ``variances`` [S, P, cells, measures];
    returns [S, P]."""
    S = means.shape[0]
    current, noise = means[:, 0], variances[:, 0]  # [S, cells, measures]
    total, squares, noise_total = current.sum(0), (current**2).sum(0), noise.sum(0)
    # subject s at candidate p: the sums over subjects with s's row swapped
    mine, mine_noise = current[:, None], noise[:, None]
    sum_ = total - mine + means
    var = (squares - mine**2 + means**2 - sum_**2 / S) / (S - 1)
    var = var - (noise_total - mine_noise + variances) / S  # E[var of noisy means] - true var
    with warnings.catch_warnings():  # a measure a cell does not compare: NaN throughout
        warnings.simplefilter("ignore", RuntimeWarning)
        log_ratio = 0.5 * np.log(np.maximum(var, 1e-4 * scale**2) / scale**2)
    return np.nansum(log_ratio**2, axis=(-2, -1))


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
              units: torch.Tensor | None = None,
              spread_weight: float = 0.0) -> tuple[torch.Tensor, list[dict]]:  # fmt: skip
    """Each subject's vector (rows of ``start`` [S, dim]) searched for the one whose simulated
    cell means match ``targets`` [S, cells, measures] (``scale`` [cells, measures]: the panel's
    between-subject sd). Every step draws ``candidates`` vectors per subject around its
    search's mean (the mean itself among them, measured again), simulates each ``episodes``
    times per cell, and moves the mean and sd towards the best quarter. ``units`` [dim]: the
    search's scale per coordinate (None: the subjects' spread in ``start``).
    ``spread_weight``: each candidate's error also counts, this many times,
    :func:`spread_gap` (the subjects' spread per cell against ``scale``, the others at their
    means): matching each subject's means leaves the spread to the sum of their misses, which
    the decoder can bias in one direction in a cell. Returns the searched means and, per step,
    the summed error of the means (``error``; with the spread term, ``spread``: its gap at the
    means) and of the best candidates (``best``)."""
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
        means = means.reshape(S, candidates, *means.shape[1:])
        variances = variances.reshape(S, candidates, *variances.shape[1:])
        err = squared_error(means, variances, targets[:, None], scale)
        record = {"step": step, "error": float(err[:, 0].sum())}
        if spread_weight > 0:
            gap = spread_gap(means, variances, scale)
            err = err + spread_weight * gap
            record["spread"] = float(gap[0, 0])
        elite = torch.as_tensor(np.argsort(err, axis=1)[:, :keep])
        chosen = torch.gather(z, 1, elite[..., None].expand(-1, -1, dim))
        mean = (1 - SMOOTHING) * mean + SMOOTHING * chosen.mean(1)
        sd = (1 - SMOOTHING) * sd + SMOOTHING * chosen.std(1).maximum(SD_FLOOR * spread)
        history.append({**record, "best": float(err.min(1).sum())})
    return mean, history
