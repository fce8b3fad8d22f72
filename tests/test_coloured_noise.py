"""Coloured (1/f**beta) action noise (susacer_jax/core/coloured_noise.py).

The Fourier amplitudes are checked exactly against the ``colorednoise`` package (same standard normals in, same
sequences out); the sequences' spectrum and variance statistically, with fixed seeds and tolerances derived from the
sample size in each test's docstring; the per-environment process by hand on small cases.
"""

import math

import colorednoise
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import polygamma

from susacer_jax.core import coloured_noise

# ---------------------------------------------------------------------------------------------------------------
# the spectrum
# ---------------------------------------------------------------------------------------------------------------


# fmin = 0.5 with odd T is left out: colorednoise's DC amplitude is inf there (no frequency reaches 0.5); ours is white.
@pytest.mark.parametrize(
    "length, fmin",
    [(t, f) for t in (8, 9, 256, 257) for f in (0.0, 0.1, 0.5) if not (f == 0.5 and t % 2)],
)
@pytest.mark.parametrize("beta", [0.0, 0.5, 1.0, 2.0])
def test_amplitudes_reproduce_colorednoise_exactly(length, fmin, beta):
    """The same standard normals through our amplitudes and an irfft give colorednoise's own sequences.

    ``Generator.normal(scale=s)`` is ``s * standard_normal()``, and colorednoise draws all real parts, then all
    imaginary parts (zeroing some afterwards), so a Generator with the same seed hands us its normals.
    """
    rows, freqs = 5, length // 2 + 1
    theirs = colorednoise.powerlaw_psd_gaussian(beta, (rows, length), fmin=fmin, random_state=np.random.default_rng(7))
    normals = np.random.default_rng(7).standard_normal((2, rows, freqs))
    amplitude = coloured_noise.fourier_amplitudes(beta, length, fmin).astype(np.float64)
    ours = np.fft.irfft(normals[0] * amplitude[0] + 1j * normals[1] * amplitude[1], n=length, axis=-1)
    np.testing.assert_allclose(ours, theirs, rtol=1e-5, atol=1e-5 * np.abs(theirs).max())


def test_fmin_above_every_frequency_is_white():
    amplitude = coloured_noise.fourier_amplitudes(2.0, 9, 0.5)  # frequencies 0, 1/9, ..., 4/9 < 0.5
    assert np.all(np.isfinite(amplitude))
    np.testing.assert_allclose(amplitude[0, 1:], amplitude[0, 1])  # one amplitude, the DC term's real part sqrt(2) up
    np.testing.assert_allclose(amplitude[0, 0], math.sqrt(2.0) * amplitude[0, 1], rtol=1e-6)


def _log_periodogram(x: np.ndarray) -> np.ndarray:
    """log of the periodogram along axis 1 of [num_envs, T, action_dim], averaged over the M = envs x dims sequences."""
    power = np.abs(np.fft.rfft(x.astype(np.float64), axis=1)) ** 2
    return np.log(power.mean(axis=(0, 2)))


def _slope_and_tolerance(log_power: np.ndarray, bins: np.ndarray, num_sequences: int) -> tuple[float, float]:
    """Least-squares slope of log power against log frequency over ``bins``, and 4 of its standard errors.

    Each bin of a Gaussian sequence's periodogram is (power) x chi^2_2 / 2, independent across bins (the generator's
    coefficients are independent and rfft inverts its irfft exactly), so the average over M sequences is
    (power) x Gamma(M, 1/M) and its log has variance trigamma(M) ~ 1/M. The ordinary least-squares slope on
    x = log f then has standard error sqrt(trigamma(M) / sum (x - mean x)^2).
    """
    x = np.log(bins / 1.0)
    y = log_power[bins]
    xc = x - x.mean()
    slope = float(np.sum(xc * (y - y.mean())) / np.sum(xc**2))
    se = math.sqrt(float(polygamma(1, num_sequences)) / float(np.sum(xc**2)))
    return slope, 4.0 * se


@pytest.mark.parametrize("beta", [0.0, 1.0, 2.0])
def test_spectrum_slope_is_minus_beta(beta):
    """Average periodogram of M = 400 x 5 = 2000 sequences of T = 512; fit over bins 4 .. 240 of 0 .. 256.

    Left out: the DC bin (no power law there), bins 1-3 (the lowest, where the cutoff 1/T sits) and the top 16 bins
    up to the Nyquist bin (real-only coefficient there, chi^2_1). Tolerance: 4 standard errors of the slope
    (:func:`_slope_and_tolerance`), sqrt(trigamma(2000)) = 0.0224 per bin, about 0.0065 on the slope.
    """
    num_envs, action_dim, length = 400, 5, 512
    x = np.asarray(coloured_noise.coloured_sequences(jax.random.key(1), beta, (num_envs, action_dim), length))
    assert x.shape == (num_envs, length, action_dim) and x.dtype == np.float32
    slope, tolerance = _slope_and_tolerance(_log_periodogram(x), np.arange(4, 241), num_envs * action_dim)
    assert tolerance < 0.01
    assert abs(slope + beta) < tolerance, (slope, tolerance)


def test_spectrum_is_flat_below_fmin():
    """beta = 1 with fmin = 1/16 on T = 512: bins 1 .. 31 (f < fmin) carry the power of bin 32, bins above fall as 1/f.

    Same statistics and 4-standard-error tolerances as :func:`test_spectrum_slope_is_minus_beta` (M = 2000).
    """
    num_envs, action_dim, length = 400, 5, 512
    x = np.asarray(coloured_noise.coloured_sequences(jax.random.key(2), 1.0, (num_envs, action_dim), length, 1 / 16))
    log_power = _log_periodogram(x)
    flat, tolerance = _slope_and_tolerance(log_power, np.arange(1, 33), num_envs * action_dim)
    assert abs(flat) < tolerance, (flat, tolerance)
    slope, tolerance = _slope_and_tolerance(log_power, np.arange(40, 241), num_envs * action_dim)
    assert abs(slope + 1.0) < tolerance, (slope, tolerance)


# ---------------------------------------------------------------------------------------------------------------
# the variance, against colorednoise's sequences
# ---------------------------------------------------------------------------------------------------------------


def _expected_variances(beta: float, length: int) -> tuple[float, float]:
    """E[y_t^2] and E[a sequence's sample variance (ddof 0)], from the amplitudes.

    y_t = (X_0 + X_{T/2} (-1)^t + 2 sum_mid Re(X_k e^{2 pi i k t / T})) / T: the DC and Nyquist terms add their
    variance / T^2, each middle term 2 (var re + var im) / T^2. A sequence's own mean removes exactly the DC term.
    """
    a2 = coloured_noise.fourier_amplitudes(beta, length).astype(np.float64) ** 2
    total = a2[0, 0] + 2.0 * np.sum(a2[:, 1:]) - (a2[0, -1] if length % 2 == 0 else 0.0)
    return float(total / length**2), float((total - a2[0, 0]) / length**2)


@pytest.mark.parametrize("beta", [0.0, 1.0, 2.0])
def test_variance_matches_colorednoise(beta):
    """Mean per-sequence sample variance and mean square of M = 2000 sequences of T = 1000, ours vs colorednoise's.

    colorednoise's normaliser leaves the DC term out, so the sample variance (mean removed) is 1 in expectation up to
    a Nyquist correction of order 1/T, while the mean square is above 1 (1.0015, 1.074, 1.304 for beta = 0, 1, 2):
    the two generators are compared with each other, and each with the expected values :func:`_expected_variances`.
    Tolerance: 5 standard errors of the difference of two means over M independent sequences,
    sqrt(s_ours^2 / M + s_theirs^2 / M) with s the sample std across sequences (for one generator against the exact
    expectation, 5 of its own standard errors).
    """
    num_envs, action_dim, length = 500, 4, 1000
    m = num_envs * action_dim
    ours = np.asarray(coloured_noise.coloured_sequences(jax.random.key(3), beta, (num_envs, action_dim), length))
    ours = np.moveaxis(ours, 1, -1).reshape(m, length).astype(np.float64)
    theirs = colorednoise.powerlaw_psd_gaussian(beta, (m, length), random_state=np.random.default_rng(3))
    expected_square, expected_var = _expected_variances(beta, length)
    for stat, expected in ((lambda y: y.var(axis=1), expected_var), (lambda y: (y**2).mean(axis=1), expected_square)):
        a, b = stat(ours), stat(theirs)
        se_a, se_b = a.std(ddof=1) / math.sqrt(m), b.std(ddof=1) / math.sqrt(m)
        assert abs(a.mean() - b.mean()) < 5.0 * math.hypot(se_a, se_b), (a.mean(), b.mean())
        assert abs(a.mean() - expected) < 5.0 * se_a, (a.mean(), expected)
        assert abs(b.mean() - expected) < 5.0 * se_b, (b.mean(), expected)
    assert expected_var == pytest.approx(1.0, abs=1e-3)
    assert expected_square == pytest.approx(
        {0.0: 2 * length / (2 * length - 3), 1.0: 1.0737, 2.0: 1.3043}[beta], rel=1e-4
    )


# ---------------------------------------------------------------------------------------------------------------
# the per-environment process
# ---------------------------------------------------------------------------------------------------------------


def _step(state, seed, starts):
    return coloured_noise.next(state, jax.random.key(seed), jnp.asarray(starts, bool))


def test_init():
    state = coloured_noise.init(jax.random.key(0), 3, 2, 4, 1.0)
    assert state.sequences.shape == (3, 4, 2) and state.sequences.dtype == jnp.float32
    assert state.amplitude.shape == (2, 3)
    np.testing.assert_array_equal(np.asarray(state.index), [0, 0, 0])
    assert state.index.dtype == jnp.int32


def test_reads_in_order_and_replaces_per_env_at_episode_start():
    state = coloured_noise.init(jax.random.key(0), 3, 2, 4, 1.0)
    first = np.asarray(state.sequences)

    state, noise = _step(state, 1, [False, False, False])
    np.testing.assert_array_equal(np.asarray(noise), first[:, 0])
    np.testing.assert_array_equal(np.asarray(state.sequences), first)
    np.testing.assert_array_equal(np.asarray(state.index), [1, 1, 1])

    state, noise = _step(state, 2, [False, True, False])  # env 1 starts an episode
    second = np.asarray(state.sequences)
    np.testing.assert_array_equal(second[[0, 2]], first[[0, 2]])
    assert not np.allclose(second[1], first[1])
    np.testing.assert_array_equal(np.asarray(noise)[[0, 2]], first[[0, 2], 1])
    np.testing.assert_array_equal(np.asarray(noise)[1], second[1, 0])
    np.testing.assert_array_equal(np.asarray(state.index), [2, 1, 2])


def test_replaces_a_used_up_sequence_for_that_env_only():
    length = 4
    state = coloured_noise.init(jax.random.key(0), 3, 2, length, 2.0)
    state, _ = _step(state, 1, [False, False, False])
    state, _ = _step(state, 2, [False, True, False])  # env 1 restarts: one step behind the others from here
    for seed in range(3, 5):
        state, _ = _step(state, seed, [False, False, False])
    np.testing.assert_array_equal(np.asarray(state.index), [4, 3, 4])  # envs 0 and 2 used up, env 1 one step left
    before = np.asarray(state.sequences)

    state, noise = _step(state, 5, [False, False, False])
    after = np.asarray(state.sequences)
    np.testing.assert_array_equal(np.asarray(state.index), [1, 4, 1])
    np.testing.assert_array_equal(after[1], before[1])
    np.testing.assert_array_equal(np.asarray(noise)[1], before[1, 3])
    for env in (0, 2):
        assert not np.allclose(after[env], before[env])
        np.testing.assert_array_equal(np.asarray(noise)[env], after[env, 0])

    state, _ = _step(state, 6, [False, False, False])
    np.testing.assert_array_equal(np.asarray(state.index), [2, 1, 2])  # now env 1's sequence is replaced
    assert not np.allclose(np.asarray(state.sequences)[1], after[1])


def test_no_env_due_means_no_draw():
    state = coloured_noise.init(jax.random.key(0), 2, 3, 8, 1.0)
    a, noise_a = _step(state, 1, [False, False])
    b, noise_b = _step(state, 2, [False, False])  # another key, same result: the key is not used
    np.testing.assert_array_equal(np.asarray(a.sequences), np.asarray(b.sequences))
    np.testing.assert_array_equal(np.asarray(noise_a), np.asarray(noise_b))


def test_scan_under_jit_matches_eager_steps():
    num_envs, length, steps = 3, 5, 12
    starts = np.zeros((steps, num_envs), bool)
    starts[0] = True
    starts[3, 1] = True
    starts[7, 2] = True
    keys = jax.random.split(jax.random.key(4), steps)
    state0 = coloured_noise.init(jax.random.key(5), num_envs, 2, length, 1.0)

    @jax.jit
    def rollout(state, keys, starts):
        return jax.lax.scan(lambda s, xs: coloured_noise.next(s, *xs), state, (keys, starts))

    final, noises = rollout(state0, keys, jnp.asarray(starts))
    state = state0
    for t in range(steps):
        state, noise = coloured_noise.next(state, keys[t], jnp.asarray(starts[t]))
        np.testing.assert_allclose(np.asarray(noises[t]), np.asarray(noise), rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(final.index), np.asarray(state.index))
    np.testing.assert_array_equal(np.asarray(final.index), [2, 4, 5])  # last start or refill at steps 10, 8, 7


def _stream(beta: float, num_envs: int, action_dim: int, length: int, steps: int, seed: int) -> np.ndarray:
    """[steps, num_envs, action_dim] noise from the process run under jit, episodes of 50 steps ending in turn."""
    starts = (np.arange(steps)[:, None] + np.arange(num_envs)[None, :]) % 50 == 0
    state = coloured_noise.init(jax.random.key(seed), num_envs, action_dim, length, beta)
    keys = jax.random.split(jax.random.key(seed + 1), steps)
    step = jax.jit(lambda s, xs: coloured_noise.next(s, *xs))
    _, noises = jax.lax.scan(step, state, (keys, jnp.asarray(starts)))
    return np.asarray(noises, np.float64)


def test_white_process_is_uncorrelated_with_unit_variance():
    """beta = 0: lag-1 correlation of the stream, sum x_t x_{t+1} / sum x_t^2 over n = 199 x 64 x 3 pairs, is 0
    within 4 / sqrt(n) = 0.0164 (its std for independent Gaussians is 1/sqrt(n)); its mean square is
    2T / (2T - 3) = 1.0094 (T = 160, module docstring) within 5 standard errors, sqrt(2 / N) for N = 200 x 64 x 3
    independent squares of unit-variance Gaussians (their variance is 2)."""
    x = _stream(0.0, 64, 3, 160, 200, seed=10)
    n = x[1:].size
    lag1 = float(np.sum(x[1:] * x[:-1]) / np.sum(x[:-1] ** 2))
    assert abs(lag1) < 4.0 / math.sqrt(n), lag1
    assert abs(np.mean(x**2) - 320 / 317) < 5.0 * math.sqrt(2.0 / x.size)


def test_pink_process_is_correlated_across_steps():
    """beta = 1 read step by step keeps its correlation (reading order, not random positions): lag-1 correlation
    of pink noise with T = 160 is about 0.6, far above the white noise bound 0.0164 of the test above."""
    x = _stream(1.0, 64, 3, 160, 200, seed=11)
    lag1 = float(np.sum(x[1:] * x[:-1]) / np.sum(x[:-1] ** 2))
    assert lag1 > 0.4, lag1


# ---------------------------------------------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"beta": -0.5}, "beta"),
        ({"beta": float("nan")}, "beta"),
        ({"length": 1}, "length"),
        ({"length": 0}, "length"),
        ({"length": 4.0}, "length"),
        ({"fmin": 0.6}, "fmin"),
        ({"fmin": -0.1}, "fmin"),
        ({"num_envs": 0}, "num_envs"),
        ({"action_dim": 0}, "action_dim"),
    ],
)
def test_bad_input_raises_one_line_naming_the_field(kwargs, field):
    args = {"num_envs": 2, "action_dim": 2, "length": 8, "beta": 1.0, "fmin": 0.0} | kwargs
    with pytest.raises(ValueError, match=field) as info:
        coloured_noise.init(jax.random.key(0), **args)
    assert "\n" not in str(info.value)
    if field not in ("num_envs", "action_dim"):
        with pytest.raises(ValueError, match=field):
            coloured_noise.coloured_sequences(jax.random.key(0), args["beta"], (2, 2), args["length"], args["fmin"])
