"""The thesis' claims, checked on a comparison grid, one row per (claim, person, ID, controller,
comparator), as ``claims.json`` holds them.

A claim that a controller is cheaper or better than another is *reproduced* when the estimate
(the mean paired difference, episode by episode) says so, its interval excludes 0 (the
seed-level interval when the controller has two or more training seeds, else the bootstrap over
episodes) and the controller completes the task: it parks in at least ``MIN_SUCCESS`` of
episodes and at most ``MAX_SUCCESS_GAP`` below the comparator. A cheaper controller that leaves
the cart standing is *not reproduced: does not complete the task*. When only the estimate says
so the verdict is *inconclusive*; otherwise *not reproduced*.

The costs are the thesis' trial-level ``cost_trial``; the abstract's claim (ANN+DDQN lowers both
effort and jerk against ANN-only) is checked on raw effort (J) and jerk (m^2/s^5).
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from comanip.config import CONTROLLERS
from comanip.evaluation.statistics import bootstrap_means, percentile, verdict_interval

MIN_SUCCESS = 0.95  # a controller that claims to be better parks in at least this fraction
MAX_SUCCESS_GAP = 0.02  # and at most this far below its comparator
CLAIM_COLUMNS = ("claim", "person", "id", "controller", "comparator", "measure", "verdict",
                 "reason", "estimate", "ci95", "seed_ci95", "success",
                 "comparator_success")  # fmt: skip


def completes(success: float, comparator_success: float) -> str:
    """Empty if a controller's task completion allows a claim that it is better, else why not."""
    if not success >= MIN_SUCCESS:
        return f"parks in {success:.0%} of episodes (< {MIN_SUCCESS:.0%})"
    if success < comparator_success - MAX_SUCCESS_GAP:
        return (f"parks in {success:.0%} of episodes, {comparator_success - success:.0%} below "
                f"the comparator's {comparator_success:.0%}")  # fmt: skip
    return ""


def verdict(estimate: float, interval: tuple[float, float], incomplete: str) -> tuple[str, str]:
    """(verdict, reason) of "lower is better" for a difference controller - comparator."""
    lo, hi = interval
    if incomplete:
        return "not reproduced: does not complete the task", incomplete
    if not estimate < 0:
        return "not reproduced", f"the estimate {estimate:+.4g} is not below 0"
    if hi < 0:
        return "reproduced", f"the interval [{lo:+.4g}, {hi:+.4g}] is below 0"
    return "inconclusive", f"the estimate is below 0 but the interval [{lo:+.4g}, {hi:+.4g}] is not"


def _row(claim: str, person: str, fid, controller: str, comparator: str, pair: dict,
         success: float, comparator_success: float) -> dict:  # fmt: skip
    interval = verdict_interval(pair)
    v, reason = verdict(pair["mean"], interval, completes(success, comparator_success))
    seed_ci = [pair["seed_lo"], pair["seed_hi"]] if pair["seeds"] >= 2 else None
    return {"claim": claim, "person": person, "id": fid, "controller": controller,
            "comparator": comparator, "measure": pair["key"], "verdict": v, "reason": reason,
            "estimate": pair["mean"], "ci95": [pair["lo"], pair["hi"]], "seed_ci95": seed_ci,
            "success": success, "comparator_success": comparator_success,
            "reproduced": v == "reproduced"}  # fmt: skip


def check(rates: dict, pairs: dict) -> list[dict]:
    """Every claim for every (person, ID) of the grid.

    ``rates[(person, id, controller)]``: the pooled success rate; ``pairs[(person, id, a, b,
    measure)]``: the paired statistics of ``a - b`` (:func:`~comanip.evaluation.statistics.
    paired_stats`)."""
    out = []
    for person, fid in sorted({(p, i) for p, i, _ in rates}):
        present = [c for c in CONTROLLERS if (person, fid, c) in rates]

        def add(claim, a, b, measure, person=person, fid=fid):
            pair = pairs.get((person, fid, a, b, measure))
            if pair is not None:
                out.append(_row(claim, person, fid, a, b, pair, rates[(person, fid, a)],
                                rates[(person, fid, b)]))  # fmt: skip

        for b in (c for c in present if c != "ddqn"):
            add("ANN+DDQN has the lowest total cost", "ddqn", b, "cost_trial")
        for measure in ("effort", "jerk"):
            add("ANN+DDQN lowers both effort and jerk against ANN-only", "ddqn", "ann", measure)
        for a in (c for c in ("ann", "ddqn") if c in present):
            for b in (c for c in present if c.startswith("fixed_")):
                add("adaptive controllers need the least effort", a, b, "effort")
        for a in (c for c in ("fixed_min", "fixed_nom") if c in present):
            for b in (c for c in present if c not in ("fixed_min", "fixed_nom")):
                add("fixed min/nom give the least jerk", a, b, "jerk")
    return out


def growth(person: str, by_id: dict, rates: dict, n_boot: int, confidence: float,
           rng: np.random.Generator) -> dict | None:  # fmt: skip
    """"The advantage of ANN+DDQN over ANN-only grows at ID 6": the paired cost_trial difference
    ddqn - ann at ID 6 minus that at ID 4 is below 0. ``by_id[fid]`` = (diffs, seeds) of the
    episode-paired differences; the seed-level interval is Welch's over the per-seed means of
    the two IDs, the bootstrap one resamples each ID independently."""
    if not {4, 6} <= set(by_id):
        return None
    means = {}
    seed_means = {}
    for fid in (4, 6):
        diffs, seeds = by_id[fid]
        means[fid] = bootstrap_means(diffs, seeds, n_boot, rng)
        seed_means[fid] = np.array([np.nanmean(diffs[seeds == s]) for s in np.unique(seeds)])
    estimate = float(np.nanmean(by_id[6][0]) - np.nanmean(by_id[4][0]))
    lo, hi = percentile(means[6] - means[4], confidence)
    seed_ci = welch(seed_means[6], seed_means[4], confidence)
    seeds = min(len(seed_means[4]), len(seed_means[6]))
    interval = tuple(seed_ci) if seeds >= 2 else (lo, hi)
    worst = min((4, 6), key=lambda f: rates[(person, f, "ddqn")])
    incomplete = completes(rates[(person, worst, "ddqn")], rates[(person, worst, "ann")])
    v, reason = verdict(estimate, interval, f"at ID {worst}: {incomplete}" if incomplete else "")
    return {"claim": "the advantage of ANN+DDQN over ANN-only grows at ID 6", "person": person,
            "id": "6 vs 4", "controller": "ddqn", "comparator": "ann",
            "measure": "cost_trial (ddqn - ann) at ID 6 minus at ID 4", "verdict": v,
            "reason": reason, "estimate": estimate, "ci95": [lo, hi],
            "seed_ci95": list(seed_ci) if seeds >= 2 else None,
            "success": rates[(person, worst, "ddqn")],
            "comparator_success": rates[(person, worst, "ann")],
            "reproduced": v == "reproduced"}  # fmt: skip


def welch(a: np.ndarray, b: np.ndarray, confidence: float) -> tuple[float, float]:
    """Welch's t-interval of mean(a) - mean(b)."""
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if a.size < 2 or b.size < 2:
        return float("nan"), float("nan")
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    se = np.sqrt(va + vb)
    if se == 0:
        d = float(a.mean() - b.mean())
        return d, d
    dof = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
    half = float(stats.t.ppf(0.5 + confidence / 2.0, dof) * se)
    d = float(a.mean() - b.mean())
    return d - half, d + half


def summarize(found: list[dict]) -> list[dict]:
    """One line per (claim, person, ID): reproduced when every row of it is."""
    groups: dict[tuple, list[dict]] = {}
    for c in found:
        groups.setdefault((c["claim"], c["person"], c["id"]), []).append(c)
    out = []
    for (claim, person, fid), rows in groups.items():
        n = sum(r["reproduced"] for r in rows)
        kinds = sorted({r["verdict"] for r in rows})
        out.append({"claim": claim, "person": person, "id": fid, "rows": len(rows),
                    "reproduced_rows": n, "reproduced": n == len(rows),
                    "verdicts": kinds})  # fmt: skip
    return out
