"""Unit tests of susacer_jax.core.losses and susacer_jax.core.distributions (docs/algorithm.md,
"Importance weights" and "The update").

Every expected number is worked out by hand (arithmetic in the comments) or by a plain numpy loop written from the
formulas of docs/algorithm.md, never by calling or mirroring the vectorised code under test.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from susacer_jax.core import losses
from susacer_jax.core.distributions import gaussian_log_prob

# ---------------------------------------------------------------------------------------------------------------
# log_importance_ratios
# ---------------------------------------------------------------------------------------------------------------


def _log_rho(log_prob_now, log_prob_behaviour, new, forced, p_now, p_behaviour, length):
    return np.asarray(
        losses.log_importance_ratios(
            jnp.asarray(log_prob_now, jnp.float32),
            jnp.asarray(log_prob_behaviour, jnp.float32),
            jnp.asarray(new, bool),
            jnp.asarray(forced, bool),
            jnp.asarray(p_now, jnp.float32),
            jnp.asarray(p_behaviour, jnp.float32),
            jnp.asarray(length, jnp.int32),
        )
    )


# One trajectory per kind of step, n = 4:
#   log pi now        = [-1.0, -2.0, -0.5, -1.5]
#   log pi behaviour  = [-1.5, -1.0, -1.0, -0.7]
#   policy log ratio  = [ 0.5, -1.0,  0.5, -0.8]
#   p_j (behaviour)   = [ 0.2, 0.25,  0.4,  0.1], p now = 0.5
LP_NOW = [-1.0, -2.0, -0.5, -1.5]
LP_BEH = [-1.5, -1.0, -1.0, -0.7]
P_BEH = [0.2, 0.25, 0.4, 0.1]


def test_log_ratios_one_step_of_each_kind():
    # j=0: new, forced=False (an agent step by construction)       -> policy ratio alone: 0.5 (no p/p_0 factor)
    # j=1: sustained                                                -> log((1-0.5)/(1-0.25)) = log(2/3)
    # j=2: new, not forced                                          -> log(0.5/0.4) + 0.5 = log(1.25) + 0.5
    # j=3: new, forced                                              -> policy ratio alone: -0.8
    out = _log_rho([LP_NOW], [LP_BEH], [[True, False, True, True]], [[False, False, False, True]], 0.5, [P_BEH], [4])
    expected = [0.5, math.log(2.0 / 3.0), math.log(1.25) + 0.5, -0.8]
    np.testing.assert_allclose(out[0], expected, rtol=1e-6, atol=1e-6)


def test_log_ratio_first_step_is_policy_ratio_even_when_flags_say_sustained():
    # Step 0 always uses the policy ratio, whatever its flags: 0.5 (not log((1-p)/(1-p_0)) = log(0.5/0.8)).
    out = _log_rho([LP_NOW], [LP_BEH], [[False, False, True, True]], [[False, False, False, True]], 0.5, [P_BEH], [4])
    assert out[0, 0] == pytest.approx(0.5, abs=1e-6)


def test_log_ratio_forced_step_ignores_p_even_if_p_differs():
    # j=1 new and forced with p_now = 0.9, p_1 = 0.25: ratio = policy ratio alone = -1.0 (no log(0.9/0.25)).
    out = _log_rho([LP_NOW], [LP_BEH], [[True, True, False, False]], [[True, True, False, False]], 0.9, [P_BEH], [4])
    assert out[0, 1] == pytest.approx(-1.0, abs=1e-6)
    # j=2, j=3 sustained: log((1-0.9)/(1-0.4)) = log(1/6) and log(0.1/0.9) = log(1/9).
    np.testing.assert_allclose(out[0, 2:], [math.log(1 / 6), math.log(1 / 9)], rtol=1e-5)


def test_log_ratios_past_the_length_are_zero():
    # Same step kinds as above, but L = 2 and L = 1: only j < L keep their value, the rest is exactly 0.
    new = [[True, False, True, True]] * 2
    forced = [[False, False, False, True]] * 2
    out = _log_rho([LP_NOW] * 2, [LP_BEH] * 2, new, forced, 0.5, [P_BEH] * 2, [2, 1])
    np.testing.assert_allclose(out[0], [0.5, math.log(2.0 / 3.0), 0.0, 0.0], rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(out[1, 1:], [0.0, 0.0, 0.0])
    assert out[1, 0] == pytest.approx(0.5, abs=1e-6)


def test_p_now_one_on_sustained_data_gives_zero_weight_past_first_sustain_and_no_nan():
    # p now = 1: the sustained steps j=1 and j=3 give log(1-1) - log(1-p_j) = -inf; j=2 (new, not forced) gives
    # log(1/0.4) + 0.5. Row 2 has L = 1, so its sustained j=1 is past the end and must be 0, not -inf.
    new = [[True, False, True, False], [True, False, True, False]]
    forced = [[False, False, False, False]] * 2
    out = _log_rho([LP_NOW] * 2, [LP_BEH] * 2, new, forced, 1.0, [P_BEH] * 2, [4, 1])
    assert out[0, 0] == pytest.approx(0.5, abs=1e-6)
    assert np.isneginf(out[0, 1]) and np.isneginf(out[0, 3])
    assert out[0, 2] == pytest.approx(math.log(2.5) + 0.5, rel=1e-6)
    np.testing.assert_array_equal(out[1, 1:], [0.0, 0.0, 0.0])

    rho, log_is = losses.truncated_weights(jnp.asarray(out), jnp.float32(3.0))
    rho, log_is = np.asarray(rho), np.asarray(log_is)
    assert not np.any(np.isnan(rho)) and not np.any(np.isnan(log_is))
    # rho^1 = 3 tanh(e^0.5 / 3) for both rows; row 0: IS^m = 0 for m >= 2, so rho^m is exactly 0.
    first = 3.0 * math.tanh(math.exp(0.5) / 3.0)
    np.testing.assert_allclose(rho[:, 0], [first, first], rtol=1e-6)
    np.testing.assert_array_equal(rho[0, 1:], [0.0, 0.0, 0.0])
    # row 1 (L = 1) holds rho^1 for m > L.
    np.testing.assert_allclose(rho[1, 1:], [first] * 3, rtol=1e-6)


# ---------------------------------------------------------------------------------------------------------------
# truncated_weights
# ---------------------------------------------------------------------------------------------------------------


def _numpy_truncated_weights(log_rho, b):
    """rho^m = b tanh(IS^m / b), IS^m = prod_{j<m} rho_j (ratio space, plain loops)."""
    batch, n = log_rho.shape
    out = np.zeros((batch, n))
    for i in range(batch):
        for m in range(1, n + 1):
            importance = 1.0
            for j in range(m):
                importance *= math.exp(log_rho[i, j])
            out[i, m - 1] = b * math.tanh(importance / b)
    return out


@pytest.mark.parametrize("b", [3.0, 0.5])
def test_truncated_weights_against_numpy(b):
    rng = np.random.default_rng(0)
    log_rho = rng.normal(0.0, 1.0, size=(6, 5))
    rho, log_is = losses.truncated_weights(jnp.asarray(log_rho, jnp.float32), jnp.float32(b))
    np.testing.assert_allclose(np.asarray(rho), _numpy_truncated_weights(log_rho, b), rtol=1e-5, atol=1e-6)
    # log IS^m is the log of the prefix product.
    expected_log_is = np.array([[sum(row[: m + 1]) for m in range(5)] for row in log_rho])
    np.testing.assert_allclose(np.asarray(log_is), expected_log_is, rtol=1e-5, atol=1e-5)


def test_truncated_weights_hand_numbers():
    # log rho = [log 2, log 3, log 0.5], b = 3: IS = [2, 6, 3]; rho = 3 tanh([2/3, 2, 1]).
    log_rho = jnp.log(jnp.asarray([[2.0, 3.0, 0.5]]))
    rho, _ = losses.truncated_weights(log_rho, jnp.float32(3.0))
    expected = [3 * math.tanh(2 / 3), 3 * math.tanh(2.0), 3 * math.tanh(1.0)]
    np.testing.assert_allclose(np.asarray(rho)[0], expected, rtol=1e-6)
    # The soft truncation never exceeds b.
    assert np.all(np.asarray(rho) < 3.0)


def test_weights_hold_past_the_length():
    # The weight for m > L equals the m = L weight, because log rho_j = 0 for j >= L.
    rng = np.random.default_rng(1)
    n = 5
    batch = 5
    lp_now = rng.normal(-1.0, 0.5, size=(batch, n))
    lp_beh = rng.normal(-1.0, 0.5, size=(batch, n))
    new = rng.random((batch, n)) < 0.5
    new[:, 0] = True
    forced = new & (rng.random((batch, n)) < 0.3)
    p_beh = rng.uniform(0.2, 0.8, size=(batch, n))
    length = np.array([1, 2, 3, 4, 5])
    log_rho = _log_rho(lp_now, lp_beh, new, forced, 0.4, p_beh, length)
    rho, _ = losses.truncated_weights(jnp.asarray(log_rho), jnp.float32(3.0))
    rho = np.asarray(rho)
    for i, length_i in enumerate(length):
        for m in range(length_i + 1, n + 1):
            assert rho[i, m - 1] == rho[i, length_i - 1]
    # And the weights up to L agree with a numpy loop over the ratio of each step kind (docs/algorithm.md,
    # "Importance weights").
    for i, length_i in enumerate(length):
        importance = 1.0
        for m in range(1, length_i + 1):
            j = m - 1
            policy = math.exp(lp_now[i, j] - lp_beh[i, j])
            if j == 0 or forced[i, j]:
                ratio = policy
            elif new[i, j]:
                ratio = 0.4 / p_beh[i, j] * policy
            else:
                ratio = 0.6 / (1.0 - p_beh[i, j])
            importance *= ratio
            assert rho[i, m - 1] == pytest.approx(3.0 * math.tanh(importance / 3.0), rel=1e-5)


# ---------------------------------------------------------------------------------------------------------------
# n_step_advantages
# ---------------------------------------------------------------------------------------------------------------


def _advantages(rewards, values, bootstrap, terminated, length, gamma):
    return np.asarray(
        losses.n_step_advantages(
            jnp.asarray(rewards, jnp.float32),
            jnp.asarray(values, jnp.float32),
            jnp.asarray(bootstrap, jnp.float32),
            jnp.asarray(terminated, bool),
            jnp.asarray(length, jnp.int32),
            jnp.float32(gamma),
        )
    )


def _numpy_advantages(rewards, values, bootstrap, terminated, length, gamma):
    """A^m = sum_{i<m} g^i r_i + g^m V(s_m) - V(s_0), V(s_L) = 0 if terminated else bootstrap; A^m = A^L, m > L."""
    batch, n = rewards.shape
    out = np.zeros((batch, n))
    for i in range(batch):
        for m in range(1, n + 1):
            horizon = min(m, length[i])
            ret = 0.0
            for k in range(horizon):
                ret += gamma**k * rewards[i, k]
            if horizon < length[i]:
                tail = values[i, horizon]
            else:
                tail = 0.0 if terminated[i] else bootstrap[i]
            out[i, m - 1] = ret + gamma**horizon * tail - values[i, 0]
    return out


# n = 3, gamma = 0.5, r = [1, 2, 4], V = [10, 20, 40], bootstrap 80.
HAND_R = [1.0, 2.0, 4.0]
HAND_V = [10.0, 20.0, 40.0]


@pytest.mark.parametrize(
    "length, terminated, expected",
    [
        # L=3, truncated/no end: A1 = 1 + .5*20 - 10 = 1; A2 = 1 + .5*2 + .25*40 - 10 = 2;
        #                        A3 = 1 + 1 + .25*4 + .125*80 - 10 = 3
        (3, False, [1.0, 2.0, 3.0]),
        # L=3, terminated: V(s_3) = 0 -> A3 = 1 + 1 + 1 - 10 = -7 (A1, A2 unchanged)
        (3, True, [1.0, 2.0, -7.0]),
        # L=2, truncated: A1 = 1 + .5*20 - 10 = 1; A2 = 1 + 1 + .25*80 - 10 = 12; A3 = A2 (r_2 = 4 ignored)
        (2, False, [1.0, 12.0, 12.0]),
        # L=2, terminated: A2 = 1 + 1 - 10 = -8, held
        (2, True, [1.0, -8.0, -8.0]),
        # L=1, truncated: A1 = 1 + .5*80 - 10 = 31, held
        (1, False, [31.0, 31.0, 31.0]),
        # L=1, terminated: A1 = 1 - 10 = -9, held
        (1, True, [-9.0, -9.0, -9.0]),
    ],
)
def test_advantages_hand_worked(length, terminated, expected):
    out = _advantages([HAND_R], [HAND_V], [80.0], [terminated], [length], 0.5)
    np.testing.assert_allclose(out[0], expected, rtol=1e-6, atol=1e-5)


@pytest.mark.parametrize("n", [1, 2, 5])
def test_advantages_against_numpy_loop(n):
    rng = np.random.default_rng(n)
    batch = 4 * n
    rewards = rng.normal(size=(batch, n))
    values = rng.normal(size=(batch, n))
    bootstrap = rng.normal(size=batch)
    length = np.array([1 + (i % n) for i in range(batch)])
    terminated = np.array([(i // n) % 2 == 1 for i in range(batch)])  # every L with both True and False
    out = _advantages(rewards, values, bootstrap, terminated, length, 0.9)
    np.testing.assert_allclose(out, _numpy_advantages(rewards, values, bootstrap, terminated, length, 0.9), atol=2e-5)


def test_advantages_hold_past_length():
    rng = np.random.default_rng(7)
    n = 4
    rewards = rng.normal(size=(4, n))
    values = rng.normal(size=(4, n))
    out = _advantages(rewards, values, rng.normal(size=4), [False, True, False, True], [1, 2, 3, 4], 0.95)
    for i, length_i in enumerate([1, 2, 3, 4]):
        for m in range(length_i + 1, n + 1):
            assert out[i, m - 1] == out[i, length_i - 1]


# ---------------------------------------------------------------------------------------------------------------
# weighted_advantage, critic_loss, bound_penalty, actor_loss
# ---------------------------------------------------------------------------------------------------------------


def test_weighted_advantage_hand_numbers():
    # row 0: (1*2 + 2*(-1) + 0.5*4) / 3 = (2 - 2 + 2) / 3 = 2/3; row 1: (3*1 + 0*5 + 1*(-6)) / 3 = -1
    weights = jnp.asarray([[1.0, 2.0, 0.5], [3.0, 0.0, 1.0]])
    advantages = jnp.asarray([[2.0, -1.0, 4.0], [1.0, 5.0, -6.0]])
    np.testing.assert_allclose(np.asarray(losses.weighted_advantage(weights, advantages)), [2 / 3, -1.0], rtol=1e-6)


def test_weighted_advantage_is_stop_gradient():
    weights = jnp.asarray([[1.0, 2.0, 0.5], [3.0, 0.0, 1.0]])
    advantages = jnp.asarray([[2.0, -1.0, 4.0], [1.0, 5.0, -6.0]])
    grad_w, grad_a = jax.grad(lambda w, a: jnp.sum(losses.weighted_advantage(w, a) ** 2), argnums=(0, 1))(
        weights, advantages
    )
    np.testing.assert_array_equal(np.asarray(grad_w), 0.0)
    np.testing.assert_array_equal(np.asarray(grad_a), 0.0)
    # ... while the critic loss still differentiates in V(s_0): d loss / d V_b = -d_b / B = [-1/3, 0.5].
    d = losses.weighted_advantage(weights, advantages)
    grad_v = jax.grad(lambda v: losses.critic_loss(v, d))(jnp.asarray([1.0, 2.0]))
    np.testing.assert_allclose(np.asarray(grad_v), [-(2 / 3) / 2, 1.0 / 2], rtol=1e-6)


def test_critic_loss_hand_numbers():
    # -mean([3*2, -1*4]) = -mean([6, -4]) = -1
    assert float(losses.critic_loss(jnp.asarray([3.0, -1.0]), jnp.asarray([2.0, 4.0]))) == pytest.approx(-1.0)


def test_bound_penalty_hand_numbers():
    mean = jnp.asarray([[0.5, 1.5], [-2.0, 0.2], [1.0, -1.0]])
    # row 0: 0 + 0.5^2 = 0.25; row 1: 1.0^2 + 0 = 1.0; row 2: |mu| = 1 exactly -> 0
    np.testing.assert_allclose(np.asarray(losses.bound_penalty(mean)), [0.25, 1.0, 0.0], rtol=1e-6)
    # bound 0.4: row 0: 0.1^2 + 1.1^2 = 1.22; row 1: 1.6^2 + 0 = 2.56; row 2: 0.6^2 * 2 = 0.72
    np.testing.assert_allclose(np.asarray(losses.bound_penalty(mean, 0.4)), [1.22, 2.56, 0.72], rtol=1e-5)


def test_actor_loss_hand_numbers():
    log_prob = jnp.asarray([-1.0, -2.0])
    mean = jnp.asarray([[0.5, 1.5], [-2.0, 0.2]])
    d = jnp.asarray([2.0, 1.0])
    # -mean([-1*2, -2*1]) = 2; penalty mean([0.25, 1.0]) = 0.625; total = 2 + 0.1 * 0.625 = 2.0625
    assert float(losses.actor_loss(log_prob, mean, d, jnp.float32(0.1))) == pytest.approx(2.0625, rel=1e-6)
    assert float(losses.actor_loss(log_prob, mean, d, jnp.float32(0.0))) == pytest.approx(2.0, rel=1e-6)


def test_valid_mask_hand():
    np.testing.assert_array_equal(
        np.asarray(losses.valid_mask(jnp.asarray([1, 3, 2]), 3)),
        [[True, False, False], [True, True, True], [True, True, False]],
    )


# ---------------------------------------------------------------------------------------------------------------
# gaussian_log_prob
# ---------------------------------------------------------------------------------------------------------------


def test_gaussian_log_prob_scalar_std_against_scipy():
    rng = np.random.default_rng(3)
    action = rng.normal(size=(5, 3))
    mean = rng.normal(size=(5, 3))
    out = gaussian_log_prob(jnp.asarray(action, jnp.float32), jnp.asarray(mean, jnp.float32), jnp.float32(0.3))
    expected = stats.norm.logpdf(action, loc=mean, scale=0.3).sum(axis=-1)
    np.testing.assert_allclose(np.asarray(out), expected, rtol=1e-5, atol=1e-5)


def test_gaussian_log_prob_vector_std_against_scipy():
    rng = np.random.default_rng(4)
    action = rng.normal(size=(2, 4, 3))
    mean = rng.normal(size=(2, 4, 3))
    std = np.array([0.2, 1.0, 2.5])
    out = gaussian_log_prob(jnp.asarray(action, jnp.float32), jnp.asarray(mean, jnp.float32), jnp.asarray(std))
    expected = stats.norm.logpdf(action, loc=mean, scale=std).sum(axis=-1)
    assert out.shape == (2, 4)
    np.testing.assert_allclose(np.asarray(out), expected, rtol=1e-5, atol=1e-5)


def test_gaussian_log_prob_hand_number():
    # 1-D, action = mean: -log(0.5) - 0.5 log(2 pi) = 0.693147 - 0.918939 = -0.225791
    out = gaussian_log_prob(jnp.asarray([0.3]), jnp.asarray([0.3]), jnp.float32(0.5))
    assert float(out) == pytest.approx(math.log(2.0) - 0.5 * math.log(2 * math.pi), rel=1e-6)


def test_weight_diagnostics_against_numpy():
    from susacer_jax.algos.acer import weight_diagnostics

    rng = np.random.default_rng(4)
    weights = rng.uniform(0.0, 3.0, size=(32, 4)).astype(np.float32)
    valid = np.arange(4)[None, :] < rng.integers(1, 5, size=32)[:, None]
    got = weight_diagnostics(jnp.asarray(weights), jnp.asarray(valid), jnp.asarray(3.0))
    inside = weights[valid]
    np.testing.assert_allclose(float(got["weight_p95"]), np.percentile(inside, 95.0), rtol=1e-6)
    np.testing.assert_allclose(float(got["weight_above_half_b"]), np.mean(inside > 1.5), rtol=1e-6)
    # Steps outside their windows count in neither: weights of 100 there change nothing.
    again = weight_diagnostics(jnp.asarray(np.where(valid, weights, 100.0)), jnp.asarray(valid), jnp.asarray(3.0))
    assert float(again["weight_p95"]) == float(got["weight_p95"])
