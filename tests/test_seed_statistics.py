"""Welch's one-sided test, its power and the gap a number of seeds can detect (analysis/seed_statistics.py), against
scipy's test on simulated runs and against the power figures published with the HalfCheetah comparison."""

import numpy as np
import pytest
from scipy import stats

from susacer_jax.analysis import seed_statistics


def test_welch_p_is_scipys_one_sided_welch_test_and_nan_without_spread():
    x, y = np.array([3059.0, 2900, 3200, 3100, 2950]), np.array([2562.0, 2100, 2900, 2800, 2400])
    mean_x, mean_y = x.mean(), y.mean()
    vx, vy = x.var(ddof=1) / 5, y.var(ddof=1) / 5
    t = (mean_x - mean_y) / np.sqrt(vx + vy)
    df = (vx + vy) ** 2 / (vx**2 / 4 + vy**2 / 4)
    assert seed_statistics.welch_p(x, y) == pytest.approx(stats.t.sf(t, df), rel=1e-12)  # by hand
    assert seed_statistics.welch_p(y, x) == pytest.approx(1 - stats.t.sf(t, df), rel=1e-9)
    assert np.isnan(seed_statistics.welch_p(x[:1], y)) and np.isnan(seed_statistics.welch_p([1.0, 1.0], [2.0, 2.0]))


def test_power_matches_simulated_welch_tests():
    """20000 simulated comparisons of 5 runs against 5 at the paper's HalfCheetah spreads (151 and 362) and gap
    (497): the fraction the test finds at 5% is within 4 standard errors (0.0029) plus the noncentral-t
    approximation's own error (about 0.01 at 5 runs) of ``welch_power``."""
    rng = np.random.default_rng(0)
    x, y = rng.normal(497.0, 151.0, (20000, 5)), rng.normal(0.0, 362.0, (20000, 5))
    found = (stats.ttest_ind(x, y, axis=1, equal_var=False, alternative="greater").pvalue < 0.05).mean()
    assert seed_statistics.welch_power(497.0, 151.0, 362.0, 5, 5) == pytest.approx(found, abs=4 * 0.0029 + 0.01)


def test_the_published_power_figures_and_the_detectable_gap():
    # With the paper's spreads, 5 seeds detect its HalfCheetah gap with about 80% power and 7 with about 90%.
    assert seed_statistics.welch_power(497.0, 151.0, 362.0, 5, 5) == pytest.approx(0.79, abs=0.01)
    assert seed_statistics.welch_power(497.0, 151.0, 362.0, 7, 7) == pytest.approx(0.92, abs=0.01)
    gap = seed_statistics.detectable_gap(151.0, 362.0, 5)
    assert seed_statistics.welch_power(gap, 151.0, 362.0, 5, 5) == pytest.approx(0.8, abs=1e-9)
    assert 497.0 < gap < 510.0
    # Equal spreads: Welch's degrees of freedom are 2 (n - 1), and the power is Student's test's, exactly.
    ncp = 1.0 / np.sqrt(2 / 5)
    assert seed_statistics.welch_power(1.0, 1.0, 1.0, 5, 5) == pytest.approx(stats.nct.sf(stats.t.ppf(0.95, 8), 8, ncp))
    # More seeds detect smaller gaps; the t's heavier tails make every gap larger than the normal approximation's.
    gaps = [seed_statistics.detectable_gap(1.0, 1.0, n) for n in (3, 5, 7, 13)]
    assert gaps == sorted(gaps, reverse=True)
    assert gaps[1] > (stats.norm.ppf(0.95) + stats.norm.ppf(0.8)) * np.sqrt(2 / 5)


def test_welch_summary_by_hand_and_the_gap_unequal_seeds_detect():
    # 3 runs against 4: the gap of the means, the t statistic and Welch's degrees of freedom by hand.
    x, y = np.array([900.0, 700, 800]), np.array([500.0, 600, 950, 650])
    vx, vy = x.var(ddof=1) / 3, y.var(ddof=1) / 4  # 10000/3 and 37500/4
    t = (800.0 - 675.0) / np.sqrt(vx + vy)
    df = (vx + vy) ** 2 / (vx**2 / 2 + vy**2 / 3)
    summary = seed_statistics.welch_summary(x, y)
    assert summary["gap"] == 125.0
    assert summary["p_ahead"] == pytest.approx(stats.t.sf(t, df), rel=1e-12)
    assert summary["p_behind"] == pytest.approx(stats.t.cdf(t, df), rel=1e-9)
    # The detectable gap is the one the test finds with 80% power at these spreads and seeds (3 and 4).
    assert seed_statistics.welch_power(summary["detectable"], 100.0, np.sqrt(37500.0), 3, 4) == pytest.approx(0.8)
    # With as many seeds on each side it is detectable_gap's equal-seed answer.
    assert seed_statistics.detectable_gap(100.0, 200.0, 5, n_y=5) == seed_statistics.detectable_gap(100.0, 200.0, 5)
    # One run on a side: no test and no detectable gap, only the gap.
    one = seed_statistics.welch_summary(x[:1], y)
    assert one["gap"] == 225.0 and all(np.isnan(one[k]) for k in ("p_ahead", "p_behind", "detectable"))
