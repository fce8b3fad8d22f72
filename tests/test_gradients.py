"""acer_gradients (susacer_jax/algos/acer.py) against an independent numpy computation with linear networks.

With a linear actor mu(s) = s W + c and a linear critic V(s) = s w + c the SusACER gradients have closed forms
(docs/algorithm.md, "The update"): d is a constant, so with B trajectories
  critic: dL/dw = -mean_b d_b s0_b,   dL/dc = -mean_b d_b
  actor:  dL/dmu0_b = -(1/B) d_b (a0_b - mu0_b) / sigma^2 + coef (1/B) 2 max(0, |mu0_b| - 1) sign(mu0_b)
          dL/dW = sum_b dL/dmu0_b s0_b (outer),  dL/dc = sum_b dL/dmu0_b.
Everything below is computed in plain numpy loops, in ratio space (no logs), from the formulas of docs/algorithm.md
("Importance weights", "The update").
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from susacer_jax.algos.acer import Schedule, acer_gradients, make_hyper
from susacer_jax.core.replay import Trajectories, Transition

B, N, OBS_DIM = 3, 3, 2


def actor_apply(params, obs):
    return obs @ params["W"] + params["c"]


def critic_apply(params, obs):
    return obs @ params["w"] + params["c"]


ACTOR = {"W": np.array([[0.8], [-0.6]]), "c": np.array([0.3])}
CRITIC = {"w": np.array([0.5, -0.25]), "c": np.array(0.1)}

# s0 of the three trajectories: mu0 = 1.5*0.8 + 1.0*0.6 + 0.3 = 2.1 (> 1),
#                               mu0 = 0.16 - 0.3 + 0.3 = 0.16,
#                               mu0 = -0.8 - 0.6 + 0.3 = -1.1 (< -1)
OBS = np.array(
    [
        [[1.5, -1.0], [0.4, 0.2], [-0.3, 0.7]],
        [[0.2, 0.5], [1.0, 1.0], [0.5, -0.5]],
        [[-1.0, 1.0], [0.3, 0.3], [0.9, -0.2]],
    ]
)
NEXT_OBS = np.array(
    [
        [[0.4, 0.2], [-0.3, 0.7], [1.2, 0.8]],  # no end: bootstrap from next_obs[2] = [1.2, 0.8]
        [[1.0, 1.0], [2.0, -1.0], [0.1, 0.1]],  # terminated at j=1: V(s_2) = 0 ([2, -1] never used)
        [[-0.5, 2.0], [0.9, -0.2], [0.0, 0.4]],  # truncated at j=0: bootstrap from the true final obs [-0.5, 2]
    ]
)
ACTION = np.array([[[1.7], [1.7], [0.2]], [[0.5], [-0.4], [0.9]], [[-1.3], [0.6], [0.0]]])
REWARD = np.array([[1.0, -0.5, 2.0], [0.3, 1.2, -3.0], [2.5, 0.7, 0.1]])
TERMINATED = np.array([[False, False, False], [False, True, False], [False, False, False]])
TRUNCATED = np.array([[False, False, False], [False, False, False], [True, False, False]])
# b0: new forced (episode start), sustained, new not forced.
# b1: new not forced, new forced (hold limit), then another episode (forced start).
# b2: new not forced, then another episode.
NEW = np.array([[True, False, True], [True, True, True], [True, True, False]])
FORCED = np.array([[True, False, False], [False, True, True], [False, True, False]])
LOG_PROB = np.array([[-0.9, -0.9, -1.4], [-0.2, -1.1, -0.5], [-0.6, -0.3, -0.8]])
P_BEH = np.array([[0.5, 0.5, 0.25], [0.5, 0.4, 0.4], [0.8, 0.8, 0.8]])
LENGTH = np.array([3, 2, 1])


def _batch(new=NEW, forced=FORCED, p_beh=P_BEH, reward=REWARD, obs=OBS):
    data = Transition(
        obs=jnp.asarray(obs, jnp.float32),
        action=jnp.asarray(ACTION, jnp.float32),
        reward=jnp.asarray(reward, jnp.float32),
        terminated=jnp.asarray(TERMINATED),
        truncated=jnp.asarray(TRUNCATED),
        next_obs=jnp.asarray(NEXT_OBS, jnp.float32),
        new=jnp.asarray(new),
        forced=jnp.asarray(forced),
        log_prob=jnp.asarray(LOG_PROB, jnp.float32),
        p=jnp.asarray(p_beh, jnp.float32),
    )
    return Trajectories(data=data, length=jnp.asarray(LENGTH, jnp.int32))


def _numpy_reference(p, std, b, gamma, coef, new=NEW, forced=FORCED, p_beh=P_BEH):
    """All intermediate quantities and gradients of docs/algorithm.md ("The update") with plain loops."""

    def mu(s):
        return s[0] * ACTOR["W"][0, 0] + s[1] * ACTOR["W"][1, 0] + ACTOR["c"][0]

    def value(s):
        return s[0] * CRITIC["w"][0] + s[1] * CRITIC["w"][1] + float(CRITIC["c"])

    def density(a, m):
        return math.exp(-0.5 * ((a - m) / std) ** 2) / (std * math.sqrt(2 * math.pi))

    out = {"rho": np.zeros((B, N)), "weights": np.zeros((B, N)), "adv": np.zeros((B, N)), "d": np.zeros(B)}
    out["is"] = np.zeros((B, N))
    for i in range(B):
        length = LENGTH[i]
        # step ratios rho_j, j < L (docs/algorithm.md, "Importance weights")
        for j in range(length):
            policy = density(ACTION[i, j, 0], mu(OBS[i, j])) / math.exp(LOG_PROB[i, j])
            if j == 0 or forced[i, j]:
                out["rho"][i, j] = policy
            elif new[i, j]:
                out["rho"][i, j] = p / p_beh[i, j] * policy
            else:
                out["rho"][i, j] = (1.0 - p) / (1.0 - p_beh[i, j])
        # IS^m, rho^m and A^m for m = 1..n, held at m = L beyond L
        last = length - 1
        final_value = 0.0 if TERMINATED[i, last] else value(NEXT_OBS[i, last])
        for m in range(1, N + 1):
            horizon = min(m, length)
            importance = 1.0
            for j in range(horizon):
                importance *= out["rho"][i, j]
            out["is"][i, m - 1] = importance
            out["weights"][i, m - 1] = b * math.tanh(importance / b)
            ret = sum(gamma**k * REWARD[i, k] for k in range(horizon))
            tail = value(OBS[i, horizon]) if horizon < length else final_value
            out["adv"][i, m - 1] = ret + gamma**horizon * tail - value(OBS[i, 0])
        out["d"][i] = sum(out["weights"][i, m] * out["adv"][i, m] for m in range(N)) / N

    s0 = OBS[:, 0]
    mu0 = np.array([mu(s) for s in s0])
    a0 = ACTION[:, 0, 0]
    d = out["d"]
    out["mu0"], out["v0"] = mu0, np.array([value(s) for s in s0])
    out["critic_w"] = -np.mean(d[:, None] * s0, axis=0)
    out["critic_c"] = -np.mean(d)
    dmu = np.zeros(B)
    for i in range(B):
        dmu[i] = -d[i] * (a0[i] - mu0[i]) / std**2 / B
        dmu[i] += coef * 2.0 * max(0.0, abs(mu0[i]) - 1.0) * np.sign(mu0[i]) / B
    out["actor_W"] = np.sum(dmu[:, None] * s0, axis=0)[:, None]
    # Scale of the summed terms: the float32 result can cancel down to far below it, so absolute tolerances are
    # taken relative to this (float32 eps ~ 6e-8 times a handful of operations -> 1e-5 is generous).
    out["actor_scale"] = float(np.sum(np.abs(dmu[:, None] * s0)))
    out["critic_scale"] = float(np.mean(np.abs(d[:, None] * s0)) + np.mean(np.abs(d)))
    out["actor_c"] = np.array([np.sum(dmu)])
    log_pi0 = np.array([math.log(density(a0[i], mu0[i])) for i in range(B)])
    penalty = np.array([max(0.0, abs(m) - 1.0) ** 2 for m in mu0])
    out["actor_loss"] = -np.mean(log_pi0 * d) + coef * np.mean(penalty)
    out["critic_loss"] = -np.mean(out["v0"] * d)
    return out


def _run(p, std, b=3.0, gamma=0.9, coef=0.1, **overrides):
    hyper = make_hyper(
        e0=2.0, te=1000.0, actor_lr=1e-3, critic_lr=1e-3, b=b, sigma0=0.4, gamma=gamma, bound_penalty=coef
    )
    schedule = Schedule(expected_hold=jnp.float32(1.0 / p), p=jnp.float32(p), std=jnp.float32(std))
    actor_params = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), ACTOR)
    critic_params = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), CRITIC)
    fn = jax.jit(lambda a, c, batch, s, h: acer_gradients(actor_apply, critic_apply, a, c, batch, s, h))
    return fn(actor_params, critic_params, _batch(**overrides), schedule, hyper)


@pytest.mark.parametrize("p, std, b, coef", [(0.4, 0.5, 3.0, 0.1), (0.7, 0.3, 1.5, 0.5), (0.4, 0.5, 3.0, 0.0)])
def test_gradients_match_numpy(p, std, b, coef):
    ref = _numpy_reference(p, std, b, 0.9, coef)
    # The example is not degenerate: d is non-zero in every row, the penalty is active in two rows, and
    # at least one IS^m is well above b.
    assert np.all(np.abs(ref["d"]) > 1e-2)
    assert abs(ref["mu0"][0]) > 1 and abs(ref["mu0"][2]) > 1 and abs(ref["mu0"][1]) < 1
    assert np.any(ref["is"] > b)
    actor_grads, critic_grads, metrics = _run(p, std, b=b, coef=coef)
    critic_atol, actor_atol = 1e-5 * ref["critic_scale"], 1e-5 * ref["actor_scale"]
    np.testing.assert_allclose(np.asarray(critic_grads["w"]), ref["critic_w"], rtol=1e-5, atol=critic_atol)
    np.testing.assert_allclose(float(critic_grads["c"]), ref["critic_c"], rtol=1e-5, atol=critic_atol)
    np.testing.assert_allclose(np.asarray(actor_grads["W"]), ref["actor_W"], rtol=1e-5, atol=actor_atol)
    np.testing.assert_allclose(np.asarray(actor_grads["c"]), ref["actor_c"], rtol=1e-5, atol=actor_atol)
    assert actor_grads["W"].shape == (2, 1) and actor_grads["c"].shape == (1,)
    assert critic_grads["w"].shape == (2,) and critic_grads["c"].shape == ()

    for name, value in metrics.items():
        assert np.all(np.isfinite(np.asarray(value))), name
    np.testing.assert_allclose(float(metrics["actor_loss"]), ref["actor_loss"], rtol=1e-5)
    np.testing.assert_allclose(float(metrics["critic_loss"]), ref["critic_loss"], rtol=1e-5)
    np.testing.assert_allclose(float(metrics["mean_weight"]), np.mean(ref["weights"]), rtol=1e-5)
    np.testing.assert_allclose(float(metrics["mean_abs_d"]), np.mean(np.abs(ref["d"])), rtol=1e-5)
    np.testing.assert_allclose(float(metrics["mean_value"]), np.mean(ref["v0"]), rtol=1e-5)
    assert float(metrics["mean_length"]) == pytest.approx(2.0)  # (3 + 2 + 1) / 3
    assert float(metrics["truncated_fraction"]) == pytest.approx(np.mean(ref["is"] > b))


def test_penalty_gradient_alone():
    # With coef = 1 the difference of actor gradients between coef 1 and coef 0 is the penalty's alone:
    # dmu0 = 2 max(0, |mu0| - 1) sign(mu0) / 3 = [2*1.1/3, 0, -2*0.1/3]; dW = sum_b dmu0_b s0_b
    #      = 2.2/3*[1.5, -1] - 0.2/3*[-1, 1] = [3.3/3 + 0.2/3, -2.2/3 - 0.2/3] = [3.5/3, -2.4/3]; dc = 2.0/3
    with_penalty, _, _ = _run(0.4, 0.5, coef=1.0)
    without, _, _ = _run(0.4, 0.5, coef=0.0)
    np.testing.assert_allclose(
        np.asarray(with_penalty["W"] - without["W"])[:, 0], [3.5 / 3, -2.4 / 3], rtol=1e-5, atol=1e-6
    )
    np.testing.assert_allclose(np.asarray(with_penalty["c"] - without["c"]), [2.0 / 3], rtol=1e-5)


def test_p_one_on_sustained_data_gives_finite_gradients():
    # p = 1: row 0's sustained step j=1 has rho_1 = (1 - 1)/(1 - 0.5) = 0, so its IS^2 = IS^3 = 0 and only m = 1
    # counts. Gradients must stay finite (log(1 - p) = -inf inside) and match the numpy reference.
    ref = _numpy_reference(1.0, 0.5, 3.0, 0.9, 0.1)
    assert ref["weights"][0, 1] == 0.0 and ref["weights"][0, 2] == 0.0
    actor_grads, critic_grads, metrics = _run(1.0, 0.5)
    for leaf in jax.tree.leaves((actor_grads, critic_grads, metrics)):
        assert np.all(np.isfinite(np.asarray(leaf)))
    critic_atol, actor_atol = 1e-5 * ref["critic_scale"], 1e-5 * ref["actor_scale"]
    np.testing.assert_allclose(np.asarray(critic_grads["w"]), ref["critic_w"], rtol=1e-5, atol=critic_atol)
    np.testing.assert_allclose(np.asarray(actor_grads["W"]), ref["actor_W"], rtol=1e-5, atol=actor_atol)
    np.testing.assert_allclose(float(metrics["mean_weight"]), np.mean(ref["weights"]), rtol=1e-5)


def test_data_past_the_length_does_not_matter():
    # Changing what lies past each trajectory's end (row 1: j = 2; row 2: j = 1, 2) -- flags, p, rewards and
    # observations of the next episode -- leaves the gradients unchanged.
    new, forced, p_beh, reward, obs = NEW.copy(), FORCED.copy(), P_BEH.copy(), REWARD.copy(), OBS.copy()
    new[1, 2], forced[1, 2], p_beh[1, 2], reward[1, 2], obs[1, 2] = False, False, 0.05, 100.0, [9.0, -9.0]
    new[2, 1:], forced[2, 1:], p_beh[2, 1:], reward[2, 1:], obs[2, 1:] = False, False, 0.01, -50.0, 7.0
    base = _run(0.4, 0.5)
    changed = _run(0.4, 0.5, new=new, forced=forced, p_beh=p_beh, reward=reward, obs=obs)
    for x, y in zip(jax.tree.leaves(base[:2]), jax.tree.leaves(changed[:2]), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
