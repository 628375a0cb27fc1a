"""Interval estimates for the experiments' outcomes.

- :func:`wilson_interval`: the Wilson score interval of a binomial proportion
  (Wilson 1927; recommended over the normal approximation for small n and for
  proportions near 0 or 1, Brown, Cai & DasGupta 2001).
- :func:`bootstrap_ci`: the percentile bootstrap interval of a statistic of
  independent trials (Efron & Tibshirani 1993, ch. 13), seeded by the caller.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["wilson_interval", "bootstrap_ci"]


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval ``(lo, hi)`` of ``successes`` out of ``n`` trials.

    ``n == 0`` gives ``(nan, nan)``: no trial, no information.
    """
    successes = int(successes)
    n = int(n)
    if n < 0 or successes < 0 or successes > n:
        raise ValueError(f"wilson_interval: expected 0 <= successes <= n, got successes={successes}, n={n}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"wilson_interval: confidence must lie in (0, 1), got {confidence}")
    if n == 0:
        return float("nan"), float("nan")
    # The normal quantile as scipy.special's ndtri, the function scipy.stats.norm.ppf evaluates (the same bits,
    # tests/test_stats.py), without importing scipy.stats (≈ 0.6 s CPU more, in every job that summarises).
    from scipy.special import ndtri

    z = float(ndtri(0.5 + confidence / 2.0))
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * np.sqrt(p * (1.0 - p) / n + z * z / (4 * n * n)) / denom
    # At p = 0 or 1 the bound equals the proportion exactly; clip rounding.
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return float(lo), float(hi)


def bootstrap_ci(
    values: np.ndarray,
    seed: int,
    confidence: float = 0.95,
    n_resamples: int = 2000,
    statistic: Callable[[np.ndarray], np.ndarray] | None = None,
) -> tuple[float, float]:
    """Percentile bootstrap interval ``(lo, hi)`` of ``statistic`` (default: the mean) of ``values``.

    NaN values are dropped; fewer than two finite values give ``(nan, nan)``
    (one trial has no spread to resample). ``statistic`` maps an array of
    shape (n_resamples, n) to (n_resamples,).
    """
    x = np.asarray(values, dtype=float).ravel()
    x = x[np.isfinite(x)]
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"bootstrap_ci: confidence must lie in (0, 1), got {confidence}")
    if n_resamples < 1:
        raise ValueError(f"bootstrap_ci: n_resamples must be >= 1, got {n_resamples}")
    if x.size < 2:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, size=(int(n_resamples), x.size))
    samples = x[idx]
    stats = samples.mean(axis=1) if statistic is None else np.asarray(statistic(samples), dtype=float)
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(stats, [alpha, 1.0 - alpha])
    return float(lo), float(hi)
