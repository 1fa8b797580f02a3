"""Summary statistics over seeds: median, extremes and a percentile-bootstrap interval."""

from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ["bootstrap_median_ci", "bootstrap_median_diff_ci", "fisher_exact_greater", "percentile_interval", "summarize"]


def percentile_interval(resampled: Sequence[float], confidence: float = 0.95) -> tuple[float, float]:
    """The (1−c)/2 and (1+c)/2 quantiles of bootstrap resamples of a statistic: its percentile
    interval. Non-finite resamples (a statistic undefined on that resample) are left out; none
    left gives (nan, nan)."""
    if not 0 < confidence < 1:
        raise ValueError(f"percentile_interval: confidence must be in (0, 1), got {confidence}")
    x = np.asarray(resampled, dtype=np.float64).reshape(-1)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return float("nan"), float("nan")
    lo, hi = np.quantile(x, [(1 - confidence) / 2, (1 + confidence) / 2])
    return float(lo), float(hi)


def bootstrap_median_ci(values: Sequence[float], *, confidence: float = 0.95, n_resamples: int = 10_000, seed: int = 0) -> tuple[float, float]:
    """Percentile-bootstrap confidence interval of the median of ``values``.

    Resamples with replacement ``n_resamples`` times (seeded, so the interval is reproducible)
    and returns the (1−c)/2 and (1+c)/2 quantiles of the resampled medians. With one value the
    interval is that value.
    """
    x = np.asarray(values, dtype=np.float64)
    if x.ndim != 1 or x.size == 0 or not np.all(np.isfinite(x)):
        raise ValueError(f"bootstrap_median_ci: expected a non-empty 1-D array of finite values, got {x!r}")
    if not 0 < confidence < 1:
        raise ValueError(f"bootstrap_median_ci: confidence must be in (0, 1), got {confidence}")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, size=(n_resamples, x.size))
    return percentile_interval(np.median(x[idx], axis=1), confidence)


def summarize(values: Sequence[float], *, confidence: float = 0.95, seed: int = 0) -> dict[str, float | int | list[float]]:
    """``{"n", "median", "min", "max", "mean", "ci95": [lo, hi]}`` of ``values``."""
    x = np.asarray(values, dtype=np.float64)
    lo, hi = bootstrap_median_ci(x, confidence=confidence, seed=seed)
    return {
        "n": int(x.size),
        "median": float(np.median(x)),
        "min": float(x.min()),
        "max": float(x.max()),
        "mean": float(x.mean()),
        "ci95": [lo, hi],
    }


def bootstrap_median_diff_ci(a: Sequence[float], b: Sequence[float], *, confidence: float = 0.95, n_resamples: int = 10_000,
                             seed: int = 0) -> dict[str, float | list[float]]:
    """median(a) − median(b) with a percentile-bootstrap interval, resampling each group on its own
    (independent seeds per condition): ``{"diff", "ci95": [lo, hi]}``."""
    x, y = (np.asarray(v, dtype=np.float64) for v in (a, b))
    for name, v in (("a", x), ("b", y)):
        if v.ndim != 1 or v.size == 0 or not np.all(np.isfinite(v)):
            raise ValueError(f"bootstrap_median_diff_ci: {name} must be a non-empty 1-D array of finite values, got {v!r}")
    rng = np.random.default_rng(seed)
    mx = np.median(x[rng.integers(0, x.size, size=(n_resamples, x.size))], axis=1)
    my = np.median(y[rng.integers(0, y.size, size=(n_resamples, y.size))], axis=1)
    lo, hi = percentile_interval(mx - my, confidence)
    return {"diff": float(np.median(x) - np.median(y)), "ci95": [lo, hi]}


def fisher_exact_greater(k_a: int, n_a: int, k_b: int, n_b: int) -> float:
    """One-sided Fisher exact p-value that group a's success rate exceeds group b's: the
    probability, with both margins fixed, of a having ≥ k_a of the k_a + k_b successes."""
    from math import comb

    for name, k, n in (("a", k_a, n_a), ("b", k_b, n_b)):
        if not (0 <= k <= n and n >= 1):
            raise ValueError(f"fisher_exact_greater: group {name} needs 0 <= k <= n, n >= 1; got k={k}, n={n}")
    total, hits = n_a + n_b, k_a + k_b
    denom = comb(total, hits)
    return float(sum(comb(n_a, i) * comb(n_b, hits - i) for i in range(k_a, min(n_a, hits) + 1)) / denom)
