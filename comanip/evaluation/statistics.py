"""Intervals over training seeds and episodes, and paired differences between controllers.

A learned controller varies with its training seed and, for one agent, from episode to
episode. Inference about the method is at the level of training seeds: the *seed-level*
interval is a t-interval over the per-seed means (k seeds, k - 1 degrees of freedom); the
*hierarchical bootstrap* (seeds, then episodes within each) is reported beside it. With one
run (a fixed gain, ANN-only) there is only the episode level.

Every cell of a grid runs the same episode seeds, so two controllers are compared episode by
episode: the paired difference of episode i is ``a_i - b_i`` (for each training seed of ``a``).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats


def bootstrap_means(values: np.ndarray, seeds: np.ndarray, n: int,
                    rng: np.random.Generator) -> np.ndarray:  # fmt: skip
    """``n`` bootstrap means of ``values``, resampling training seeds and then episodes within
    each (the two sources of variation of a learned controller); NaNs are dropped."""
    keep = ~np.isnan(values)
    values, seeds = values[keep], seeds[keep]
    if values.size < 2:
        return np.full(n, np.nan)
    groups = [values[seeds == s] for s in np.unique(seeds)]
    k = len(groups)
    # sums of a resample of each group, drawn independently for every (bootstrap, slot)
    sums = np.stack([g[rng.integers(g.size, size=(n, k, g.size))].sum(-1) for g in groups])
    sizes = np.array([g.size for g in groups])
    picked = rng.integers(k, size=(n, k))  # the training seeds of each bootstrap sample
    total = sums[picked, np.arange(n)[:, None], np.arange(k)[None, :]].sum(1)
    return total / sizes[picked].sum(1)


def percentile(means: np.ndarray, confidence: float) -> tuple[float, float]:
    if not np.isfinite(means).all():
        return float("nan"), float("nan")
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(means, [alpha, 1.0 - alpha])
    return float(lo), float(hi)


def bootstrap_ci(values: np.ndarray, seeds: np.ndarray, n: int, confidence: float,
                 rng: np.random.Generator) -> tuple[float, float]:  # fmt: skip
    """Percentile interval of the hierarchical bootstrap mean."""
    return percentile(bootstrap_means(values, seeds, n, rng), confidence)


def t_interval(values: np.ndarray, confidence: float) -> tuple[float, float]:
    """t-interval of the mean of ``values`` (NaN with fewer than two)."""
    a = np.asarray(values, dtype=np.float64)
    a = a[np.isfinite(a)]
    if a.size < 2:
        return float("nan"), float("nan")
    half = stats.t.ppf(0.5 + confidence / 2.0, a.size - 1) * a.std(ddof=1) / math.sqrt(a.size)
    return float(a.mean() - half), float(a.mean() + half)


def per_seed_means(values: np.ndarray, seeds: np.ndarray) -> dict[int, float]:
    """The mean of each training seed's values (NaNs dropped)."""
    out = {}
    for s in np.unique(seeds):
        v = values[(seeds == s) & np.isfinite(values)]
        out[int(s)] = float(v.mean()) if v.size else float("nan")
    return out


def difference(a: list[dict], b: list[dict], key: str) -> tuple[np.ndarray, np.ndarray]:
    """Episode-paired ``a - b`` of ``key`` and the training seed each pair belongs to. One side
    with training seeds (the learned agent) is paired seed by seed with the other's one run;
    two such sides are paired by (seed, episode)."""
    seeded_a = len({e["train_seed"] for e in a}) > 1
    seeded_b = len({e["train_seed"] for e in b}) > 1
    if seeded_b and not seeded_a:  # a - b = -(b - a), labelled by b's seeds
        diffs, seeds = difference(b, a, key)
        return -diffs, seeds
    base = {(e["train_seed"] if seeded_b else None, e["episode"]): e[key] for e in b}
    diffs = np.array([e[key] - base[(e["train_seed"] if seeded_b else None, e["episode"])]
                      for e in a], dtype=float)  # fmt: skip
    return diffs, np.array([e["train_seed"] for e in a])


def paired_stats(a: list[dict], b: list[dict], key: str, n_boot: int, confidence: float,
                 rng: np.random.Generator) -> dict:  # fmt: skip
    """Mean of the paired differences with both intervals: ``lo``/``hi`` the hierarchical
    bootstrap, ``seed_lo``/``seed_hi`` the t-interval over the per-seed mean differences (NaN
    with fewer than two training seeds), and those per-seed means."""
    diffs, seeds = difference(a, b, key)
    lo, hi = bootstrap_ci(diffs, seeds, n_boot, confidence, rng)
    per_seed = per_seed_means(diffs, seeds)
    seed_lo, seed_hi = t_interval(np.array(list(per_seed.values())), confidence)
    finite = np.isfinite(diffs)
    return {"key": key, "mean": float(diffs[finite].mean()) if finite.any() else float("nan"),
            "lo": lo, "hi": hi, "seed_lo": seed_lo, "seed_hi": seed_hi,
            "seeds": len(per_seed), "per_seed": {str(s): v for s, v in per_seed.items()},
            "pairs": int(finite.sum())}  # fmt: skip


def verdict_interval(p: dict) -> tuple[float, float]:
    """The interval a verdict uses: seed-level with two or more training seeds, else the
    bootstrap (a controller without training seeds: its episodes)."""
    if p["seeds"] >= 2 and np.isfinite(p["seed_lo"]):
        return p["seed_lo"], p["seed_hi"]
    return p["lo"], p["hi"]
