"""Interval estimates: Wilson against published values, bootstrap seeding and coverage."""

import numpy as np
import pytest

from vicdmp.report.stats import bootstrap_ci, wilson_interval


@pytest.mark.parametrize(
    "k, n, lo, hi",
    [
        # Wilson score 95 % intervals (z = 1.959964); 0/20 and 20/20 from the
        # closed form z²/(n + z²), 10/20 the textbook (0.2993, 0.7007).
        (0, 20, 0.0, 0.16113),
        (10, 20, 0.29929, 0.70071),
        (20, 20, 0.83887, 1.0),
        (1, 9, 0.01988, 0.43499),
        (9, 9, 0.70085, 1.0),
    ],
)
def test_wilson_known_values(k, n, lo, hi):
    got = wilson_interval(k, n)
    assert got[0] == pytest.approx(lo, abs=5e-5)
    assert got[1] == pytest.approx(hi, abs=5e-5)


@pytest.mark.parametrize("confidence", [0.5, 0.68, 0.8, 0.9, 0.95, 0.99, 0.999])
def test_wilson_equals_the_closed_form_with_scipy_stats_normal_quantile(confidence):
    """The quantile comes from scipy.special (cheaper to import than scipy.stats): the same bits as norm.ppf."""
    from scipy.stats import norm

    z = float(norm.ppf(0.5 + confidence / 2.0))
    for k, n in ((1, 9), (3, 20), (10, 20), (17, 40), (99, 100)):
        p = k / n
        denom = 1.0 + z * z / n
        centre, half = (p + z * z / (2 * n)) / denom, z * np.sqrt(p * (1.0 - p) / n + z * z / (4 * n * n)) / denom
        assert wilson_interval(k, n, confidence) == (centre - half, centre + half)


def test_wilson_contains_proportion_and_narrows_with_n():
    for n in (5, 20, 100):
        for k in range(0, n + 1, max(1, n // 5)):
            lo, hi = wilson_interval(k, n)
            assert 0.0 <= lo <= k / n <= hi <= 1.0
    assert np.diff(wilson_interval(50, 100)) < np.diff(wilson_interval(5, 10))


def test_wilson_rejects_bad_counts():
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(5, 3)
    assert all(np.isnan(wilson_interval(0, 0)))


def test_bootstrap_seeded_and_sensible():
    x = np.random.default_rng(0).normal(10.0, 2.0, size=40)
    a = bootstrap_ci(x, seed=1)
    b = bootstrap_ci(x, seed=1)
    c = bootstrap_ci(x, seed=2)
    assert a == b
    assert a != c
    assert a[0] < x.mean() < a[1]
    # Half-width close to 1.96 σ/√n of the mean.
    assert (a[1] - a[0]) / 2 == pytest.approx(1.96 * x.std(ddof=1) / np.sqrt(x.size), rel=0.2)


def test_bootstrap_degenerate_inputs():
    assert all(np.isnan(bootstrap_ci([1.0], seed=0)))
    assert all(np.isnan(bootstrap_ci([np.nan, 2.0], seed=0)))
    assert bootstrap_ci([3.0, 3.0, 3.0], seed=0) == (3.0, 3.0)
