"""Means with 95 % bootstrap confidence intervals, and paired comparisons over shared seeds (scipy).

Undefined values (NaN: a score no event defined in that episode) are left out and counted.
A CI needs at least two values; with all values equal it is that value (no spread to resample).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import stats

CONFIDENCE = 0.95
N_RESAMPLES = 2000
SEED = 0  # the bootstrap's own generator: the same report for the same episodes
MIN_PAIRS = 5  # fewer paired seeds than this: a bootstrap CI is too coarse to call a winner


def _ci(values: np.ndarray, statistic: Any = np.mean) -> tuple[float, float]:
    """A 95 % bootstrap CI of ``statistic`` (BCa, percentile when BCa is degenerate); NaN below 2 values."""
    if len(values) < 2:
        return math.nan, math.nan
    if np.all(values == values[0]):
        value = float(statistic(values))
        return value, value
    for method in ("BCa", "percentile"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = stats.bootstrap((values,), statistic, confidence_level=CONFIDENCE, n_resamples=N_RESAMPLES,
                                  method=method, rng=np.random.default_rng(SEED))
        low, high = float(res.confidence_interval.low), float(res.confidence_interval.high)
        if math.isfinite(low) and math.isfinite(high):
            return low, high
    return math.nan, math.nan


def mean_ci(values: Sequence[float]) -> dict[str, float]:
    """``mean``, ``ci95_low``, ``ci95_high`` over the defined values; ``n`` of them, ``n_undefined`` left out."""
    arr = np.asarray(values, dtype=float)
    ok = arr[np.isfinite(arr)]
    low, high = _ci(ok)
    return {"mean": float(ok.mean()) if len(ok) else math.nan, "ci95_low": low, "ci95_high": high,
            "n": int(len(ok)), "n_undefined": int(len(arr) - len(ok))}


def paired(a: Sequence[float], b: Sequence[float]) -> dict[str, float]:
    """A against B on the same seeds (position ``i`` of both is one seed); pairs with a NaN are left out.

    ``p_a_beats_b``: the fraction of pairs where A > B (ties apart, in ``ties``), with a bootstrap
    CI; ``mean_diff``: the mean of A − B, with its bootstrap CI (a CI that excludes 0 is a
    difference the seeds support).
    """
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if x.shape != y.shape:
        raise ValueError(f"paired: a and b need one value per seed each, got {x.shape} and {y.shape}")
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    n = int(len(x))
    wins = (x > y).astype(float)
    d = x - y
    p_low, p_high = _ci(wins)
    d_low, d_high = _ci(d)
    return {
        "n_seeds": int(len(ok)),
        "n_pairs": n,
        "wins": int(wins.sum()),
        "ties": int((x == y).sum()),
        "losses": int((x < y).sum()),
        "p_a_beats_b": float(wins.mean()) if n else math.nan,
        "p_ci95_low": p_low,
        "p_ci95_high": p_high,
        "mean_a": float(x.mean()) if n else math.nan,
        "mean_b": float(y.mean()) if n else math.nan,
        "mean_diff": float(d.mean()) if n else math.nan,
        "diff_ci95_low": d_low,
        "diff_ci95_high": d_high,
    }


def verdict(result: dict[str, float]) -> int:
    """+1 if the paired CI of A − B lies above 0, −1 if below; 0 if it includes 0, is undefined, or
    rests on fewer than :data:`MIN_PAIRS` seeds."""
    low, high = result["diff_ci95_low"], result["diff_ci95_high"]
    if result["n_pairs"] < MIN_PAIRS or not (math.isfinite(low) and math.isfinite(high)):
        return 0
    if low > 0:
        return 1
    if high < 0:
        return -1
    return 0


__all__ = ["CONFIDENCE", "MIN_PAIRS", "N_RESAMPLES", "mean_ci", "paired", "verdict"]
