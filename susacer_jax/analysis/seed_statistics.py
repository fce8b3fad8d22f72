"""Statistics over a handful of runs, as rliable recommends for RL results (Agarwal et al., NeurIPS 2021): the
interquartile mean, percentile-bootstrap 95% intervals, and the probability of improvement. The resampling is
scipy's (``scipy.stats.bootstrap``); several samples are resampled each on its own, which is the stratified
bootstrap of rliable for one task (runs are resampled within each algorithm).

With 3 runs an interval is wide and coarse (a bootstrap of 3 values takes at most 10 distinct means): it says how
little three seeds pin down, not more.
"""

from collections.abc import Callable, Sequence

import numpy as np
from scipy import stats

CONFIDENCE = 0.95
RESAMPLES = 2000
SEED = 0  # the bootstrap's own seed: a report is the same every time it is written


def iqm(values: np.ndarray, axis: int | None = -1) -> np.ndarray:
    """Interquartile mean: the mean of the middle 50% (25% cut from each end, as ``scipy.stats.trim_mean``).

    With fewer than 4 values nothing is cut (25% of 3 rounds down to 0), so it is the mean."""
    return stats.trim_mean(np.asarray(values, np.float64), 0.25, axis=axis)


def probability_of_improvement(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
    """P(X > Y) + P(X = Y) / 2 for a run X of one algorithm and a run Y of another, drawn at random from the
    samples ``x`` [..., n] and ``y`` [..., m] (the Mann-Whitney U statistic over n m, rliable's definition)."""
    x, y = np.moveaxis(np.asarray(x, np.float64), axis, -1), np.moveaxis(np.asarray(y, np.float64), axis, -1)
    greater = (x[..., :, None] > y[..., None, :]).mean(axis=(-2, -1))
    ties = (x[..., :, None] == y[..., None, :]).mean(axis=(-2, -1))
    return greater + 0.5 * ties


def interval(samples: Sequence[np.ndarray], statistic: Callable[..., np.ndarray],
             confidence: float = CONFIDENCE, resamples: int = RESAMPLES, seed: int = SEED) -> tuple[float, float]:
    """The percentile-bootstrap interval of ``statistic(*samples, axis=-1)``, each sample resampled on its own.

    (nan, nan) when a sample has fewer than 2 values or every resample gives the same value (no spread to
    resample)."""
    samples = tuple(np.asarray(s, np.float64) for s in samples)
    if any(s.size < 2 for s in samples):
        return (float("nan"), float("nan"))
    if all(np.all(s == s[0]) for s in samples):
        value = float(statistic(*samples, axis=-1))
        return (value, value)
    result = stats.bootstrap(samples, statistic, n_resamples=resamples, confidence_level=confidence,
                             method="percentile", vectorized=True, rng=np.random.default_rng(seed))
    return (float(result.confidence_interval.low), float(result.confidence_interval.high))


def iqm_interval(values: np.ndarray, **kwargs) -> tuple[float, float]:
    """95% interval of the IQM of ``values`` [n] (runs)."""
    return interval((values,), iqm, **kwargs)


def improvement_interval(x: np.ndarray, y: np.ndarray, **kwargs) -> tuple[float, float]:
    """95% interval of the probability of improvement of ``x``'s algorithm over ``y``'s."""
    return interval((x, y), probability_of_improvement, **kwargs)


def mean_interval_band(values: np.ndarray, **kwargs) -> tuple[np.ndarray, np.ndarray]:
    """Per step, the 95% interval of the mean over runs of ``values`` [runs, steps] (a learning curve's band)."""
    values = np.asarray(values, np.float64)
    bands = [interval((values[:, t],), np.mean, **kwargs) for t in range(values.shape[1])]
    low, high = (np.array(b) for b in zip(*bands, strict=True)) if bands else (np.array([]), np.array([]))
    return low, high


# ---------------------------------------------------------------------------------------------------------------
# Welch's t-test, one-sided: the secondary test of a pre-registered comparison, and the gap a number of seeds can
# detect (its power, from the noncentral t with the Welch-Satterthwaite degrees of freedom).

ALPHA = 0.05
POWER = 0.8


def welch_p(x: np.ndarray, y: np.ndarray) -> float:
    """One-sided p-value of Welch's t-test that ``x``'s mean exceeds ``y``'s; nan with fewer than 2 values in
    either sample or no spread in both."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    if x.size < 2 or y.size < 2 or (np.all(x == x[0]) and np.all(y == y[0])):
        return float("nan")
    return float(stats.ttest_ind(x, y, equal_var=False, alternative="greater").pvalue)


def welch_power(gap: float, std_x: float, std_y: float, n_x: int, n_y: int, alpha: float = ALPHA) -> float:
    """Probability that the one-sided Welch test at level ``alpha`` finds ``x`` ahead when its true mean is ``gap``
    above ``y``'s, with sample standard deviations ``std_x``, ``std_y`` (ddof 1) and ``n_x``, ``n_y`` runs."""
    vx, vy = std_x**2 / n_x, std_y**2 / n_y
    scale = np.sqrt(vx + vy)
    df = (vx + vy) ** 2 / (vx**2 / (n_x - 1) + vy**2 / (n_y - 1))
    critical = stats.t.ppf(1 - alpha, df)
    return float(stats.nct.sf(critical, df, gap / scale))


def detectable_gap(std_x: float, std_y: float, n: int, alpha: float = ALPHA, power: float = POWER,
                   n_y: int | None = None) -> float:
    """The smallest true gap between two means that the one-sided Welch test at ``alpha`` detects with probability
    ``power`` from ``n`` runs of ``x`` and ``n_y`` (default ``n``) of ``y`` (``welch_power`` solved for the gap)."""
    from scipy.optimize import brentq

    n_y = n if n_y is None else n_y
    scale = np.sqrt(std_x**2 / n + std_y**2 / n_y)
    return float(brentq(lambda gap: welch_power(gap, std_x, std_y, n, n_y, alpha) - power, 0.0, 20 * scale))


def welch_summary(x: np.ndarray, y: np.ndarray) -> dict[str, float]:
    """Welch's t-test between two groups of runs, ``x`` [n_x] and ``y`` [n_y]: ``gap`` (mean of x minus mean of y),
    ``p_ahead`` and ``p_behind`` (one-sided p-values that x's mean is above y's, and below), and ``detectable``
    (the smallest true gap the one-sided test at 5% finds with 80% power, given the two samples' standard
    deviations, ddof 1); the p-values are nan as ``welch_p`` makes them, ``detectable`` nan likewise."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    p_ahead, p_behind = welch_p(x, y), welch_p(y, x)
    detectable = float("nan")
    if not np.isnan(p_ahead):
        detectable = detectable_gap(float(x.std(ddof=1)), float(y.std(ddof=1)), x.size, n_y=y.size)
    return {"gap": float(x.mean() - y.mean()), "p_ahead": p_ahead, "p_behind": p_behind, "detectable": detectable}
