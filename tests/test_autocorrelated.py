"""Unit tests of susacer_jax.core.autocorrelated, ACERAC's mathematics (Łyskawa & Wawrzyński, "ACERAC: Efficient
reinforcement learning in fine time discretization", IEEE TNNLS 2022).

Expected numbers are worked out by hand (arithmetic in the comments) or by independent float64 numpy/scipy code: the
window's joint density is scipy's multivariate normal over a covariance built from the AR(1) recursion's linear map
(xi = G eps + c xi_{-1}, Cov = G G^T), never from the closed form or the product of conditionals under test.

Tolerances: the code under test runs in float32 (eps 1.2e-7) and the references in float64. A log-density here is a
sum of at most nA = 18 terms of size ~1 to 10, so its float32 rounding is ~1e-5 absolute (7e-6 the largest seen, the
matrix form's linear solve included): 1e-4 absolute (with 1e-5 relative) leaves a margin of 10 and still catches any
real error (a wrong variance factor, a missing conditioning term or a spurious padded term moves a log-density by
more than 0.1).
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from susacer_jax.core import autocorrelated as ac

ATOL, RTOL = 1e-4, 1e-5

# ---------------------------------------------------------------------------------------------------------------
# Independent references
# ---------------------------------------------------------------------------------------------------------------


def _recursion_map(n, alpha, p):
    """The AR(1) recursion as a linear map: xi = G eps + c xi_{-1} for unit-variance eps (units of sigma).

    p = 1: xi_k = alpha xi_{k-1} + sqrt(1 - alpha^2) eps_k from xi_{-1}; p = 0: xi_0 = eps_0 (a fresh start).
    Built by running the recursion on unit vectors, not from any closed form.
    """
    g = np.zeros((n, n))
    c = np.zeros(n)
    previous_g, previous_c = np.zeros(n), 1.0
    for k in range(n):
        unit = np.zeros(n)
        unit[k] = 1.0
        if k == 0 and not p:
            g[k], c[k] = unit, 0.0
        else:
            g[k] = alpha * previous_g + math.sqrt(1.0 - alpha**2) * unit
            c[k] = alpha * previous_c
        previous_g, previous_c = g[k], c[k]
    return g, c


def _scipy_log_density(actions, means, previous_action, previous_mean, p, length, alpha, sigma):
    """log N(vec xi_{<L}; c xi_{-1}, (G G^T)_{LxL} kron diag(sigma^2)) per window, with scipy, in float64."""
    batch, n, action_dim = actions.shape
    sigma = np.broadcast_to(np.asarray(sigma, float), (action_dim,))
    out = np.zeros(batch)
    for i in range(batch):
        g, c = _recursion_map(n, alpha, p[i])
        length_i = int(length[i])
        cov = np.kron((g @ g.T)[:length_i, :length_i], np.diag(sigma**2))
        previous_xi = previous_action[i] - previous_mean[i] if p[i] else np.zeros(action_dim)
        mean = (c[:length_i, None] * previous_xi[None, :]).ravel()
        xi = (actions[i, :length_i] - means[i, :length_i]).ravel()
        out[i] = stats.multivariate_normal(mean=mean, cov=cov).logpdf(xi)
    return out


def _f32(*arrays):
    return [jnp.asarray(np.asarray(x), jnp.float32) for x in arrays]


def _windows(seed, n, action_dim, sigma, alpha):
    """Every (p, L) pair, twice, with realistic noises on the valid block and garbage past it (and in the previous
    step where p = 0), which must contribute nothing."""
    rng = np.random.default_rng(seed)
    pairs = [(p, length) for p in (False, True) for length in range(1, n + 1)] * 2
    batch = len(pairs)
    p = np.array([pair[0] for pair in pairs])
    length = np.array([pair[1] for pair in pairs])
    sigma = np.broadcast_to(np.asarray(sigma, float), (action_dim,))
    means = rng.normal(0.0, 1.0, size=(batch, n, action_dim))
    previous_mean = rng.normal(0.0, 1.0, size=(batch, action_dim))
    xi = np.zeros((batch, n + 1, action_dim))  # index 0: xi_{-1}
    xi[:, 0] = sigma * rng.normal(size=(batch, action_dim))
    for k in range(1, n + 1):
        xi[:, k] = alpha * xi[:, k - 1] + math.sqrt(1 - alpha**2) * sigma * rng.normal(size=(batch, action_dim))
    actions = means + xi[:, 1:]
    previous_action = previous_mean + xi[:, 0]
    garbage = np.arange(n)[None, :, None] >= length[:, None, None]
    actions = np.where(garbage, 50.0, actions)
    previous_action = np.where(p[:, None], previous_action, -70.0)
    return actions, means, previous_action, previous_mean, p, length


def _density(fn, actions, means, previous_action, previous_mean, p, length, alpha, sigma):
    a, m, pa, pm = _f32(actions, means, previous_action, previous_mean)
    return np.asarray(
        fn(a, m, pa, pm, jnp.asarray(p), jnp.asarray(length, jnp.int32), jnp.float32(alpha), jnp.asarray(sigma))
    )


# ---------------------------------------------------------------------------------------------------------------
# The window's density: against scipy, product form == matrix form, by hand
# ---------------------------------------------------------------------------------------------------------------

SIGMAS = [np.float32(0.4), np.array([0.3, 0.5, 1.2], np.float32)]


def test_recursion_map_covariance_is_the_closed_form():
    # G G^T of the recursion is Lambda_1[i, j] = alpha^|i-j| - alpha^(i+j+2) (p = 1), Lambda_0 = alpha^|i-j| (p = 0).
    n, alpha = 5, 0.7
    got = np.asarray(ac.window_covariance_factor(n, jnp.float32(alpha), jnp.asarray([False, True])))
    for index, p in enumerate((False, True)):
        g, _ = _recursion_map(n, alpha, p)
        np.testing.assert_allclose(got[index], g @ g.T, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("sigma", SIGMAS, ids=["scalar_sigma", "vector_sigma"])
@pytest.mark.parametrize("n, alpha", [(4, 0.7), (6, 0.933), (1, 0.5)])
def test_log_density_against_scipy(n, alpha, sigma):
    # p = 0 and 1, every L = 1..n (full windows L = n, cut windows, L = 1); garbage past L and before p = 0 windows.
    windows = _windows(n, n, 3, sigma, alpha)
    expected = _scipy_log_density(*windows, alpha, sigma)
    got = _density(ac.window_log_density, *windows, alpha, sigma)
    np.testing.assert_allclose(got, expected, rtol=RTOL, atol=ATOL)


@pytest.mark.parametrize("sigma", SIGMAS, ids=["scalar_sigma", "vector_sigma"])
def test_product_form_equals_matrix_form(sigma):
    windows = _windows(11, 5, 3, sigma, 0.8)
    product = _density(ac.window_log_density, *windows, 0.8, sigma)
    matrix = _density(ac.window_log_density_matrix, *windows, 0.8, sigma)
    np.testing.assert_allclose(product, matrix, rtol=RTOL, atol=ATOL)
    # ... and the matrix form is scipy's number too (it is not only equal to the product form).
    np.testing.assert_allclose(matrix, _scipy_log_density(*windows, 0.8, sigma), rtol=RTOL, atol=ATOL)


# n = 2, A = 1, alpha = 0.5, sigma = 1; xi_{-1} = 2, xi_0 = 1, xi_1 = 1.5 (means 0, so a = xi).
# p = 1: N(1; 0.5*2 = 1, 0.75) N(1.5; 0.5*1 = 0.5, 0.75) = -log(2 pi 0.75) - 0.5 * (0 + 1/0.75)
#        = -1.5501949 - 0.6666667 = -2.2168616.
#        Matrix form: Lambda_1 = [[0.75, 0.375], [0.375, 0.9375]], det 0.5625 = 0.75^2; eta = [1, 0.5],
#        residual [0, 1]: quadratic = 0.75 / 0.5625 = 4/3, the same.
# p = 0: N(1; 0, 1) N(1.5; 0.5, 0.75) = -0.5 - 0.5 log(2 pi) - 2/3 - 0.5 log(2 pi 0.75)
#        = -0.5 - 0.9189385 - 0.6666667 - 0.7750975 = -2.8607027.
# p = 1, L = 1 (cut after xi_0): N(1; 1, 0.75) alone = -0.5 log(2 pi 0.75) = -0.7750975. The released code's zero
#        padding would use the n x n precision's entry (Lambda_1^-1)_00 = 0.9375 / 0.5625 = 5/3 instead of 1/0.75: with
#        xi_0 = 2 (residual 1) that is -5/6 - ... against the exact -2/3 - ... .
HAND = {"actions": [[[1.0], [1.5]]], "means": [[[0.0], [0.0]]], "previous_action": [[2.0]], "previous_mean": [[0.0]]}


@pytest.mark.parametrize("fn", [ac.window_log_density, ac.window_log_density_matrix], ids=["product", "matrix"])
@pytest.mark.parametrize(
    "p, length, expected",
    [
        (True, 2, -math.log(2 * math.pi * 0.75) - 2 / 3),
        (False, 2, -0.5 - 0.5 * math.log(2 * math.pi) - 2 / 3 - 0.5 * math.log(2 * math.pi * 0.75)),
        (True, 1, -0.5 * math.log(2 * math.pi * 0.75)),
        (False, 1, -0.5 - 0.5 * math.log(2 * math.pi)),  # N(1; 0, 1)
    ],
)
def test_log_density_hand_worked(fn, p, length, expected):
    got = _density(fn, *HAND.values(), [p], [length], 0.5, np.float32(1.0))
    assert got[0] == pytest.approx(expected, rel=1e-6, abs=1e-6)


def test_cut_window_uses_the_valid_block_not_zero_padding():
    # xi_{-1} = 2, xi_0 = 2 (residual 1 after eta_0 = 1), L = 1: exact -0.5 / 0.75 - 0.5 log(2 pi 0.75) = -1.4417642;
    # zero padding over the 2 x 2 precision would give -0.5 * 5/3 - ... = -1.6084308.
    got = _density(ac.window_log_density, [[[2.0], [9.0]]], [[[0.0], [0.0]]], [[2.0]], [[0.0]], [True], [1], 0.5, 1.0)
    assert got[0] == pytest.approx(-2 / 3 - 0.5 * math.log(2 * math.pi * 0.75), rel=1e-6)
    assert abs(got[0] - (-5 / 6 - 0.5 * math.log(2 * math.pi * 0.75))) > 0.1


def test_log_density_gradient_is_the_precision_times_the_residual():
    # d/dM log N(a - M; eta, Sigma) = Sigma^-1 (xi - eta) on the valid block, 0 past it (the actor's score, as the
    # released code's sg(Sigma^-1 vec(Delta)) . vec(M)); d/d mu(s_{t-1}) = -sum_k alpha^(k+1) (Sigma^-1 Delta)_k
    # through eta where p = 1, 0 where p = 0.
    alpha, sigma = 0.6, np.array([0.5, 1.0], np.float32)
    actions, means, previous_action, previous_mean, p, length = _windows(5, 3, 2, sigma, alpha)
    a, m, pa, pm = _f32(actions, means, previous_action, previous_mean)

    def total(m, pm):
        return jnp.sum(ac.window_log_density(a, m, pa, pm, jnp.asarray(p), jnp.asarray(length), alpha, sigma))

    grad_means, grad_previous = (np.asarray(g) for g in jax.grad(total, argnums=(0, 1))(m, pm))
    for i in range(len(p)):
        length_i, action_dim = int(length[i]), 2
        g, c = _recursion_map(3, alpha, p[i])
        cov = np.kron((g @ g.T)[:length_i, :length_i], np.diag(sigma.astype(float) ** 2))
        previous_xi = previous_action[i] - previous_mean[i] if p[i] else np.zeros(action_dim)
        residual = (actions[i, :length_i] - means[i, :length_i] - c[:length_i, None] * previous_xi).ravel()
        score = np.linalg.solve(cov, residual).reshape(length_i, action_dim)
        np.testing.assert_allclose(grad_means[i, :length_i], score, rtol=1e-4, atol=1e-4)
        np.testing.assert_array_equal(grad_means[i, length_i:], 0.0)
        expected_previous = -np.sum(c[:length_i, None] * score, axis=0) if p[i] else np.zeros(action_dim)
        np.testing.assert_allclose(grad_previous[i], expected_previous, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("sigma", SIGMAS, ids=["scalar_sigma", "vector_sigma"])
def test_log_ratio_against_scipy(sigma):
    alpha = 0.7
    actions, means_old, previous_action, previous_mean_old, p, length = _windows(21, 4, 3, sigma, alpha)
    rng = np.random.default_rng(22)
    means_now = means_old + rng.normal(0.0, 0.1, size=means_old.shape)
    previous_mean_now = previous_mean_old + rng.normal(0.0, 0.1, size=previous_mean_old.shape)
    expected = _scipy_log_density(actions, means_now, previous_action, previous_mean_now, p, length, alpha, sigma)
    expected -= _scipy_log_density(actions, means_old, previous_action, previous_mean_old, p, length, alpha, sigma)
    a, m_now, m_old, pa, pm_now, pm_old = _f32(actions, means_now, means_old, previous_action, previous_mean_now,
                                               previous_mean_old)  # fmt: skip
    rest = (jnp.asarray(p), jnp.asarray(length), alpha, jnp.asarray(sigma))
    got = jax.jit(ac.window_log_ratio)(a, m_now, m_old, pa, pm_now, pm_old, *rest)
    np.testing.assert_allclose(np.asarray(got), expected, rtol=RTOL, atol=2 * ATOL)  # a difference of two densities
    # The same actor gives ratio 1 exactly.
    same = ac.window_log_ratio(a, m_old, m_old, pa, pm_old, pm_old, *rest)
    np.testing.assert_array_equal(np.asarray(same), 0.0)


# ---------------------------------------------------------------------------------------------------------------
# Soft truncation
# ---------------------------------------------------------------------------------------------------------------


def test_truncated_window_weight_bounds():
    # b = 2: rho = [2, 1, 0, inf (exp overflows), 0.01, e^5] -> 2 tanh([1, 0.5, 0, inf, 0.005, e^5 / 2]).
    log_rho = jnp.asarray([math.log(2.0), 0.0, -jnp.inf, 1000.0, math.log(0.01), 5.0])
    got = np.asarray(ac.truncated_window_weight(log_rho, jnp.float32(2.0)))
    expected = [2 * math.tanh(1.0), 2 * math.tanh(0.5), 0.0, 2.0, 2 * math.tanh(0.005), 2 * math.tanh(math.exp(5) / 2)]
    np.testing.assert_allclose(got, expected, rtol=1e-6)
    assert np.all((got >= 0.0) & (got <= 2.0)) and not np.any(np.isnan(got))
    # Close to rho itself for rho << b: b tanh(rho / b) = rho (1 - (rho / b)^2 / 3 + ...).
    assert got[4] == pytest.approx(0.01, rel=(0.01 / 2) ** 2 / 3 + 1e-6)  # + float32 rounding of exp(log 0.01)
    # Increasing in rho (up to rho = e^2 < b = 3, before float32's tanh rounds to 1).
    grid = np.asarray(ac.truncated_window_weight(jnp.linspace(-5.0, 2.0, 71), jnp.float32(3.0)))
    assert np.all(np.diff(grid) > 0) and grid.max() < 3.0


# ---------------------------------------------------------------------------------------------------------------
# The AR(1) noise
# ---------------------------------------------------------------------------------------------------------------


def _noise_series(seed, steps, num_envs, alpha, sigma, start_probability=0.0):
    key_eps, key_start = jax.random.split(jax.random.PRNGKey(seed))
    action_dim = np.size(sigma)
    eps = jax.random.normal(key_eps, (steps, num_envs, action_dim))
    starts = jax.random.bernoulli(key_start, start_probability, (steps, num_envs)).at[0].set(True)

    def step(previous, inputs):
        xi = ac.ar1_noise_step(previous, *inputs, jnp.float32(alpha), jnp.asarray(sigma))
        return xi, xi

    _, xi = jax.lax.scan(step, jnp.zeros((num_envs, action_dim)), (eps, starts))
    return np.asarray(xi, float), np.asarray(eps, float), np.asarray(starts)


def test_noise_autocorrelation_and_variance():
    # T = 20000 steps of N = 8 envs, alpha 0.8, sigma [0.5, 2]; every env starts at step 0 (xi = sigma eps).
    # Lag-1 correlation, pooled over envs (mean known 0): SE ~ sqrt((1 - alpha^2) / (N T)) = sqrt(0.36 / 160000)
    # = 0.0015; 4 SE = 0.006. Variance mean(xi^2): relative SE ~ sqrt(2 (1 + alpha^2) / (1 - alpha^2) / (N T))
    # = sqrt(2 * 1.64 / 0.36 / 160000) = 0.0075; 4 SE = 3 %.
    steps, num_envs, alpha, sigma = 20000, 8, 0.8, np.array([0.5, 2.0], np.float32)
    xi, _, _ = _noise_series(0, steps, num_envs, alpha, sigma)
    count = steps * num_envs
    correlation_se = math.sqrt((1 - alpha**2) / count)
    variance_se = math.sqrt(2 * (1 + alpha**2) / (1 - alpha**2) / count)
    for a in range(2):
        series = xi[:, :, a]
        lag1 = np.sum(series[1:] * series[:-1]) / np.sum(series[:-1] ** 2)
        assert abs(lag1 - alpha) < 4 * correlation_se, (a, lag1)
        assert abs(np.mean(series**2) / sigma[a] ** 2 - 1.0) < 4 * variance_se, (a, np.mean(series**2))
    # Lag 2 follows the AR(1) law alpha^2. Bartlett's formula for an AR(1) series, var r_k ~ ((1 + alpha^2)
    # (1 - alpha^(2k)) / (1 - alpha^2) - 2k alpha^(2k)) / T, gives (1 - alpha^2) / T at k = 1 (the SE above) and
    # 1.0512 / T at k = 2: SE 0.0026 over both dimensions' 2 N T terms taken as N T, 4 SE = 0.010.
    lag2_se = math.sqrt(((1 + alpha**2) * (1 - alpha**4) / (1 - alpha**2) - 4 * alpha**4) / count)
    lag2 = np.sum(xi[2:] * xi[:-2]) / np.sum(xi[:-2] ** 2)
    assert abs(lag2 - alpha**2) < 4 * lag2_se


def test_noise_restarts_at_episode_starts():
    # The recursion, written out with the same eps: xi = sigma eps at a start, else alpha xi + sqrt(1 - alpha^2) ...
    steps, num_envs, alpha, sigma = 4000, 8, 0.9, np.array([0.7], np.float32)
    xi, eps, starts = _noise_series(1, steps, num_envs, alpha, sigma, start_probability=0.05)
    expected = np.zeros_like(xi)
    for t in range(steps):
        carried = alpha * expected[t - 1] + math.sqrt(1 - alpha**2) * sigma * eps[t] if t else 0.0
        expected[t] = np.where(starts[t][:, None], sigma * eps[t], carried)
    np.testing.assert_allclose(xi, expected, rtol=1e-4, atol=1e-5)
    # Across a restart the noise is independent of the one before: M ~ 0.05 * 8 * 4000 = 1600 pairs, correlation
    # SE 1 / sqrt(M) = 0.025, 4 SE = 0.1 (against alpha = 0.9 without the restart). And still N(0, sigma^2) there:
    # relative SE of mean(xi^2) over M independent draws sqrt(2 / M) = 0.035, 4 SE = 0.14.
    restart = starts[1:]
    after, before = xi[1:][restart, 0], xi[:-1][restart, 0]
    pairs = len(after)
    assert pairs > 1000
    assert abs(np.sum(after * before) / np.sqrt(np.sum(after**2) * np.sum(before**2))) < 4 / math.sqrt(pairs)
    assert abs(np.mean(after**2) / sigma[0] ** 2 - 1.0) < 4 * math.sqrt(2 / pairs)
    # A start ignores the previous noise entirely (even a huge one).
    out = ac.ar1_noise_step(jnp.full((2, 1), 1e6), jnp.asarray([[0.5], [0.5]]), jnp.asarray([True, False]), 0.9, 0.7)
    np.testing.assert_allclose(np.asarray(out)[:, 0], [0.35, 0.9e6 + math.sqrt(0.19) * 0.35], rtol=1e-6)


# ---------------------------------------------------------------------------------------------------------------
# Critic arguments, temporal difference, losses
# ---------------------------------------------------------------------------------------------------------------


def test_critic_actions_hand_numbers():
    # u_0, alpha 0.5, mu(s_t) = 0.2, a_{t-1} = 1.0, mu(s_{t-1}) = 0.4: p = 1 -> 0.2 + 0.5 * 0.6 = 0.5;
    # p = 0 -> a_t = 0.9.
    u0 = ac.critic_action_first(
        jnp.asarray([[0.9], [0.9]]), jnp.asarray([[0.2], [0.2]]), jnp.asarray([[1.0], [1.0]]),
        jnp.asarray([[0.4], [0.4]]), jnp.asarray([True, False]), 0.5,
    )  # fmt: skip
    np.testing.assert_allclose(np.asarray(u0)[:, 0], [0.5, 0.9], rtol=1e-6)
    # u_L, n = 3, a = [0.3, 0.7, -0.4], M = [0.0, 0.1, 0.6], mu(s_{t+L}) = -0.2: L = 2 -> -0.2 + 0.5 * (0.7 - 0.1)
    # = 0.1; L = 3 -> -0.2 + 0.5 * (-0.4 - 0.6) = -0.7; L = 1 -> -0.2 + 0.5 * 0.3 = -0.05.
    actions = jnp.asarray([[[0.3], [0.7], [-0.4]]] * 3)
    means = jnp.asarray([[[0.0], [0.1], [0.6]]] * 3)
    u_last = ac.critic_action_bootstrap(jnp.full((3, 1), -0.2), actions, means, jnp.asarray([2, 3, 1]), 0.5)
    np.testing.assert_allclose(np.asarray(u_last)[:, 0], [0.1, -0.7, -0.05], rtol=1e-6)


# gamma = 0.5, r = [1, 2, 4], Q(s_t, u_0) = 10, Q(s_{t+L}, u_L) = 80 (the released code's gamma^(k+1) would give, at
# L = 3: -10 + 0.5 + 0.5 + 0.5 + 10 = 1.5 instead of 3).
@pytest.mark.parametrize(
    "length, terminal, expected",
    [
        (3, False, -10 + 1 + 0.5 * 2 + 0.25 * 4 + 0.125 * 80),  # 3
        (3, True, -10 + 1 + 1 + 1),  # -7
        (2, False, -10 + 1 + 1 + 0.25 * 80),  # 12 (r_2 = 4 belongs to the next episode)
        (2, True, -10 + 1 + 1),  # -8
        (1, False, -10 + 1 + 0.5 * 80),  # 31
        (1, True, -10 + 1),  # -9
    ],
)
def test_window_td_hand_worked(length, terminal, expected):
    td = ac.window_td(
        jnp.asarray([10.0]), jnp.asarray([[1.0, 2.0, 4.0]]), jnp.asarray([80.0]), jnp.asarray([terminal]),
        jnp.asarray([length]), jnp.float32(0.5),
    )  # fmt: skip
    assert float(td[0]) == pytest.approx(expected, rel=1e-6)


def test_window_td_against_numpy_loop():
    rng = np.random.default_rng(3)
    batch, n, gamma = 24, 6, 0.97
    q_first, q_after, rewards = rng.normal(size=batch), rng.normal(size=batch), rng.normal(size=(batch, n))
    length = 1 + np.arange(batch) % n
    terminal = (np.arange(batch) // n) % 2 == 1
    expected = np.zeros(batch)
    for i in range(batch):
        expected[i] = -q_first[i] + sum(gamma**k * rewards[i, k] for k in range(length[i]))
        expected[i] += 0.0 if terminal[i] else gamma ** length[i] * q_after[i]
    q_first32, rewards32, q_after32 = _f32(q_first, rewards, q_after)
    got = ac.window_td(q_first32, rewards32, q_after32, jnp.asarray(terminal), jnp.asarray(length), gamma)
    np.testing.assert_allclose(np.asarray(got), expected, rtol=1e-5, atol=1e-5)


def test_window_bound_penalty_hand_numbers():
    # L = 2: step 0 [1.5, 0] -> 0.25, step 1 [-2, 0.5] -> 1.0, step 2 [3, 3] is past L; (0.25 + 1.0) / 2 = 0.625.
    # L = 3: (0.25 + 1.0 + 4 + 4) / 3 = 3.0833333.
    means = jnp.asarray([[[1.5, 0.0], [-2.0, 0.5], [3.0, 3.0]]] * 2)
    got = np.asarray(ac.window_bound_penalty(means, jnp.asarray([2, 3])))
    np.testing.assert_allclose(got, [0.625, 9.25 / 3], rtol=1e-6)


def test_actor_loss_hand_numbers_and_gradients():
    # B = 2: log pi = [-1, -2], d = [2, 3], L = [2, 1] -> d / L = [1, 3]: score term -mean([-1, -6]) = 3.5.
    # Penalty: window 0 (L = 2) (0.25 + 1.0) / 2 = 0.625, window 1 (L = 1) 0.25; 0.1 * mean = 0.04375.
    # Bootstrap term: rho_bar = [0.5, 1], gamma^L (1 - terminal) Q_L = [4, 10]: -mean([2, 10]) = -6.
    # Total 3.5 + 0.04375 - 6 = -2.45625.
    log_density, d, rho_bar, bootstrap = (jnp.asarray(x) for x in ([-1.0, -2.0], [2.0, 3.0], [0.5, 1.0], [4.0, 10.0]))
    length = jnp.asarray([2, 1])
    means = jnp.asarray([[[1.5, 0.0], [-2.0, 0.5]], [[1.5, 0.0], [9.0, 9.0]]])

    def loss(log_density, d, bootstrap, rho_bar):
        return ac.actor_loss(log_density, d, length, means, bootstrap, rho_bar, jnp.float32(0.1))

    assert float(loss(log_density, d, bootstrap, rho_bar)) == pytest.approx(-2.45625, rel=1e-6)
    grads = jax.grad(loss, argnums=(0, 1, 2, 3))(log_density, d, bootstrap, rho_bar)
    # d loss / d log pi = -(d / L) / B = [-0.5, -1.5]; d / d bootstrap = -rho_bar / B = [-0.25, -0.5]; d and rho_bar
    # are constants.
    np.testing.assert_allclose(np.asarray(grads[0]), [-0.5, -1.5], rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(grads[1]), 0.0)
    np.testing.assert_allclose(np.asarray(grads[2]), [-0.25, -0.5], rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(grads[3]), 0.0)


def test_critic_loss_and_weighted_td():
    # d = td rho_bar = [4 * 0.5, 8 * 0.5] = [2, 4], L = [2, 4] -> d / L = [1, 1]; Q_0 = [3, -1]: -mean([3, -1]) = -1.
    td, rho_bar = jnp.asarray([4.0, 8.0]), jnp.asarray([0.5, 0.5])
    d = ac.weighted_td(td, rho_bar)
    np.testing.assert_allclose(np.asarray(d), [2.0, 4.0])
    length, q_first = jnp.asarray([2, 4]), jnp.asarray([3.0, -1.0])
    assert float(ac.window_critic_loss(q_first, d, length)) == pytest.approx(-1.0)
    # Semi-gradient: d loss / d Q_0 = -(d / L) / B = [-0.5, -0.5]; nothing flows into td or rho_bar through d.
    grad_q = jax.grad(lambda q: ac.window_critic_loss(q, d, length))(q_first)
    np.testing.assert_allclose(np.asarray(grad_q), [-0.5, -0.5])
    grad_td, grad_rho = jax.grad(lambda t, r: ac.window_critic_loss(q_first, ac.weighted_td(t, r), length),
                                 argnums=(0, 1))(td, rho_bar)  # fmt: skip
    np.testing.assert_array_equal(np.asarray(grad_td), 0.0)
    np.testing.assert_array_equal(np.asarray(grad_rho), 0.0)


def test_discounted_bootstrap_hand_numbers():
    # gamma 0.9: L = 2 -> 0.81 * 5 = 4.05; terminal -> 0; L = 1 -> 0.9 * -2 = -1.8.
    got = ac.discounted_bootstrap(
        jnp.asarray([5.0, 5.0, -2.0]), jnp.asarray([False, True, False]), jnp.asarray([2, 2, 1]), jnp.float32(0.9)
    )
    np.testing.assert_allclose(np.asarray(got), [4.05, 0.0, -1.8], rtol=1e-6)
