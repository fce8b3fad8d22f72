"""The sustain process (susacer_jax/core/sustain.py) and its use in Acer.collect_step (docs/algorithm.md,
"The schedule", "Acting").

Schedule values are worked out by hand. The statistical tests simulate the process with fixed seeds and compare
frequencies with the probabilities docs/algorithm.md implies, with tolerances of 5 standard errors (formulas in
comments).
"""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import EnvState, StepResult, VecEnv
from susacer_jax.algos.acer import AcerConfig, make_acer, make_hyper
from susacer_jax.core import sustain

# ---------------------------------------------------------------------------------------------------------------
# schedule
# ---------------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "t, expected",
    [
        (0, 4.0),  # E_0
        (500, 2.5),  # 4 + (1 - 4) * 0.5
        (1000, 1.0),  # 4 + (1 - 4) * 1
        (2000, 1.0),  # min(t / T_E, 1) = 1
        (250, 3.25),  # 4 - 3 * 0.25
    ],
)
def test_expected_hold_length_by_hand(t, expected):
    e = sustain.expected_hold_length(jnp.asarray(t, jnp.int32), jnp.float32(4.0), jnp.float32(1000.0))
    assert float(e) == pytest.approx(expected, rel=1e-6)
    p = sustain.new_action_probability(jnp.asarray(t, jnp.int32), jnp.float32(4.0), jnp.float32(1000.0))
    assert float(p) == pytest.approx(1.0 / expected, rel=1e-6)


def test_zero_decay_time_gives_plain_acer():
    for t in (0, 10, 10**6):
        assert float(sustain.expected_hold_length(jnp.asarray(t), jnp.float32(4.0), jnp.float32(0.0))) == 1.0
        assert float(sustain.new_action_probability(jnp.asarray(t), jnp.float32(4.0), jnp.float32(0.0))) == 1.0


def test_e0_one_is_constant():
    for t in (0, 50, 5000):
        assert float(sustain.expected_hold_length(jnp.asarray(t), jnp.float32(1.0), jnp.float32(100.0))) == 1.0


@pytest.mark.parametrize(
    "expected_hold, limit, std",
    [
        (2.5, 4, 0.4 / math.sqrt(2.5)),  # below L_max: 0.4 / 1.58114 = 0.252982
        (8.0, 4, 0.2),  # above L_max: 0.4 / sqrt(4) = 0.2
        (4.0, 4, 0.2),  # at L_max
        (1.0, 4, 0.4),  # plain ACER: sigma_0
    ],
)
def test_action_std_by_hand(expected_hold, limit, std):
    out = sustain.action_std(jnp.float32(expected_hold), jnp.float32(0.4), limit)
    assert float(out) == pytest.approx(std, rel=1e-6)


def test_init_sustain_state():
    state = sustain.init_sustain_state(3, 2)
    assert state.previous_action.shape == (3, 2)
    np.testing.assert_array_equal(np.asarray(state.episode_start), [True, True, True])
    np.testing.assert_array_equal(np.asarray(state.hold_length), [0, 0, 0])


# ---------------------------------------------------------------------------------------------------------------
# decide / advance, hand cases
# ---------------------------------------------------------------------------------------------------------------

_decide = jax.vmap(sustain.decide, in_axes=(0, 0, 0, 0, 0, None, None))


def test_decide_hand_cases_with_p_zero():
    # p = 0: a new action only when forced. env 0: episode start; env 1: held 3 = L_max steps; env 2: held 2 < 3;
    # env 3: held 0 but not at an episode start (not forced: repeats).
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    candidate = jnp.asarray([[10.0], [11.0], [12.0], [13.0]])
    previous = jnp.asarray([[0.0], [1.0], [2.0], [3.0]])
    hold = jnp.asarray([5, 3, 2, 0], jnp.int32)
    start = jnp.asarray([True, False, False, False])
    decision = _decide(keys, candidate, previous, hold, start, jnp.float32(0.0), 3)
    np.testing.assert_array_equal(np.asarray(decision.new), [True, True, False, False])
    np.testing.assert_array_equal(np.asarray(decision.forced), [True, True, False, False])
    np.testing.assert_array_equal(np.asarray(decision.action)[:, 0], [10.0, 11.0, 2.0, 3.0])


def test_decide_with_p_one_is_always_new():
    keys = jax.random.split(jax.random.PRNGKey(1), 64)
    candidate = jnp.arange(64.0)[:, None]
    previous = -jnp.ones((64, 1))
    hold = jnp.ones((64,), jnp.int32)
    decision = _decide(keys, candidate, previous, hold, jnp.zeros((64,), bool), jnp.float32(1.0), 4)
    assert bool(jnp.all(decision.new)) and not bool(jnp.any(decision.forced))
    np.testing.assert_array_equal(np.asarray(decision.action), np.asarray(candidate))


def test_advance_hand_cases():
    state = sustain.SustainState(
        previous_action=jnp.asarray([[0.0], [1.0], [2.0]]),
        hold_length=jnp.asarray([1, 3, 2], jnp.int32),
        episode_start=jnp.asarray([True, False, False]),
    )
    decision = sustain.SustainDecision(
        action=jnp.asarray([[5.0], [1.0], [2.0]]),
        new=jnp.asarray([True, False, False]),
        forced=jnp.asarray([True, False, False]),
    )
    after = sustain.advance(state, decision, jnp.asarray([False, True, False]))
    # new -> 1; held -> 3 + 1 = 4 and 2 + 1 = 3
    np.testing.assert_array_equal(np.asarray(after.hold_length), [1, 4, 3])
    np.testing.assert_array_equal(np.asarray(after.episode_start), [False, True, False])
    np.testing.assert_array_equal(np.asarray(after.previous_action)[:, 0], [5.0, 1.0, 2.0])
    assert after.hold_length.dtype == jnp.int32


# ---------------------------------------------------------------------------------------------------------------
# statistical tests of the process
# ---------------------------------------------------------------------------------------------------------------


@functools.partial(jax.jit, static_argnums=(1, 2, 3))
def _simulate(key, num_envs, steps, hold_limit, p, end_prob):
    """Run decide/advance for `steps` steps over `num_envs` envs; episodes end with probability end_prob."""

    def body(carry, t):
        state, key = carry
        key, decide_key, end_key = jax.random.split(key, 3)
        # A distinct candidate per (step, env) so that a change of executed action reveals a new action.
        candidate = (t * num_envs + jnp.arange(num_envs) + 1).astype(jnp.float32)[:, None]
        decision = _decide(
            jax.random.split(decide_key, num_envs),
            candidate,
            state.previous_action,
            state.hold_length,
            state.episode_start,
            p,
            hold_limit,
        )
        ended = jax.random.uniform(end_key, (num_envs,)) < end_prob
        after = sustain.advance(state, decision, ended)
        out = {
            "new": decision.new,
            "forced": decision.forced,
            "action": decision.action[:, 0],
            "candidate": candidate[:, 0],
            "hold_before": state.hold_length,
            "start_before": state.episode_start,
            "hold_after": after.hold_length,
            "ended": ended,
        }
        return (after, key), out

    state = sustain.init_sustain_state(num_envs, 1)
    _, out = jax.lax.scan(body, (state, key), jnp.arange(steps))
    return out  # leaves [steps, num_envs]


def _capped_geometric(p, limit):
    """P(hold = k) = (1-p)^(k-1) p for k < L_max, (1-p)^(L_max-1) for k = L_max."""
    return np.array([(1 - p) ** (k - 1) * p for k in range(1, limit)] + [(1 - p) ** (limit - 1)])


@pytest.mark.parametrize("p, limit, seed", [(0.3, 4, 0), (0.6, 3, 1)])
def test_hold_lengths_are_capped_geometric(p, limit, seed):
    num_envs, steps = 2000, 200
    out = jax.tree.map(np.asarray, _simulate(jax.random.PRNGKey(seed), num_envs, steps, limit, p, 0.0))
    new = out["new"]
    # Executed actions change exactly at new actions (candidates are all distinct), and a new action is the
    # candidate while a held one is the previous action.
    np.testing.assert_array_equal(out["action"][1:] != out["action"][:-1], new[1:])
    np.testing.assert_array_equal(out["action"][new], out["candidate"][new])
    assert out["hold_after"].max() == limit and out["hold_after"].min() == 1

    # Runs between consecutive new actions are iid, so take the first K complete runs of every env (a fixed
    # number per env, to avoid the bias of keeping only runs that finish before the end). Every run is at most
    # L_max steps, so at least ceil(steps / L_max) new actions occur and K = steps // L_max - 1 runs always exist.
    runs_per_env = steps // limit - 1
    lengths = []
    for env in range(num_envs):
        starts = np.flatnonzero(new[:, env])
        assert starts[0] == 0
        gaps = np.diff(starts)
        assert gaps.max() <= limit  # never held longer than L_max
        assert len(gaps) >= runs_per_env
        lengths.append(gaps[:runs_per_env])
    lengths = np.concatenate(lengths)
    total = lengths.size

    pmf = _capped_geometric(p, limit)
    assert pmf.sum() == pytest.approx(1.0)
    for k in range(1, limit + 1):
        q = pmf[k - 1]
        standard_error = math.sqrt(q * (1 - q) / total)  # binomial proportion SE
        observed = np.mean(lengths == k)
        assert abs(observed - q) < 5 * standard_error, (k, observed, q)
    assert np.all((lengths >= 1) & (lengths <= limit))

    # mean hold = (1 - (1-p)^L_max) / p; SE = sqrt(Var / N), Var from the pmf
    mean = (1 - (1 - p) ** limit) / p
    ks = np.arange(1, limit + 1)
    assert np.sum(ks * pmf) == pytest.approx(mean)
    variance = np.sum(ks**2 * pmf) - mean**2
    assert abs(lengths.mean() - mean) < 5 * math.sqrt(variance / total)


def test_episode_starts_force_new_actions_and_draws_are_independent():
    p, limit, num_envs, steps = 0.3, 4, 2000, 100
    out = jax.tree.map(np.asarray, _simulate(jax.random.PRNGKey(2), num_envs, steps, limit, p, 0.05))
    new, forced, start = out["new"], out["forced"], out["start_before"]
    assert start[0].all()
    # An episode end forces a new action at the next step; forced <=> episode start or hold limit reached.
    np.testing.assert_array_equal(start[1:], out["ended"][:-1])
    assert np.all(new[start] & forced[start])
    np.testing.assert_array_equal(forced, start | (out["hold_before"] >= limit))
    assert np.all(new[forced])
    assert start[1:].sum() > 1000  # the episode ends really happened (about 0.05 * 2000 * 99 = 9900)

    # Unforced steps choose a new action with probability p: binomial SE = sqrt(p (1 - p) / M).
    free = ~forced
    draws = new[free]
    assert abs(draws.mean() - p) < 5 * math.sqrt(p * (1 - p) / draws.size)

    # Independence across envs: for pairs (2i, 2i+1) at steps where neither is forced, the two draws are
    # independent Bernoulli(p), so their sample correlation has SE 1/sqrt(N).
    a_free, b_free = free[:, 0::2], free[:, 1::2]
    both = a_free & b_free
    x = new[:, 0::2][both].astype(float)
    y = new[:, 1::2][both].astype(float)
    corr = np.corrcoef(x, y)[0, 1]
    assert abs(corr) < 5 / math.sqrt(x.size), corr
    # No two envs share a decision sequence.
    assert np.unique(new.T, axis=0).shape[0] == num_envs


def test_p_one_every_step_new_and_p_zero_holds_to_the_limit():
    out = jax.tree.map(np.asarray, _simulate(jax.random.PRNGKey(3), 100, 30, 4, 1.0, 0.0))
    assert out["new"].all()
    np.testing.assert_array_equal(out["hold_after"], 1)
    # p = 0: only forced new actions, at steps 0, 4, 8, ... (episode start, then every L_max = 4 steps).
    out = jax.tree.map(np.asarray, _simulate(jax.random.PRNGKey(4), 100, 30, 4, 0.0, 0.0))
    expected = (np.arange(30) % 4 == 0)[:, None].repeat(100, axis=1)
    np.testing.assert_array_equal(out["new"], expected)
    np.testing.assert_array_equal(out["forced"], expected)


# ---------------------------------------------------------------------------------------------------------------
# Acer.collect_step with a toy environment: the vmap of the sustain process inside the real acting code
# ---------------------------------------------------------------------------------------------------------------

NUM_ENVS, STEPS = 256, 48


def _toy_env(num_envs: int) -> VecEnv:
    """Episodes of 5, 6 or 7 steps (by env index); even envs terminate, odd ones truncate.

    obs = [steps taken in the episode, last action]; reward = the action.
    """
    episode_length = 5 + jnp.arange(num_envs) % 3
    terminates = jnp.arange(num_envs) % 2 == 0

    def reset(key):
        return EnvState(
            physics=jnp.zeros((num_envs,)),
            obs=jnp.zeros((num_envs, 2)),
            episode_step=jnp.zeros((num_envs,), jnp.int32),
            key=jax.random.split(key, num_envs),
        )

    def step(state, action):
        t = state.episode_step + 1
        final_obs = jnp.stack([t.astype(jnp.float32), action[:, 0]], axis=1)
        ended = t >= episode_length
        obs = jnp.where(ended[:, None], 0.0, final_obs)
        result = StepResult(
            obs=obs,
            reward=action[:, 0],
            terminated=ended & terminates,
            truncated=ended & ~terminates,
            final_obs=final_obs,
        )
        return state._replace(obs=obs, episode_step=jnp.where(ended, 0, t)), result

    return VecEnv(
        name="toy",
        backend="test",
        num_envs=num_envs,
        obs_size=2,
        action_size=1,
        episode_length=7,
        dt=0.01,
        reset=reset,
        step=step,
    )


@pytest.fixture(scope="module")
def collected():
    n = 4
    acer = make_acer(
        _toy_env(NUM_ENVS),
        AcerConfig(n=n, batch_size=8, hidden_sizes=(8,), capacity_per_env=STEPS, learning_starts=10**9),
    )
    # E_0 = 3 with a decay time far beyond this run: E_t = 3 - 2 t / 1e9 stays within 2e-5 of 3.
    hyper = make_hyper(e0=3.0, te=1e9, actor_lr=1e-3, critic_lr=1e-3, b=3.0, sigma0=0.4, gamma=0.99, bound_penalty=0.1)
    state = acer.init(jax.random.PRNGKey(5), hyper)
    # Non-zero actor output biases, so the mean action varies with the observation.
    state = state._replace(actor_params=jax.tree.map(lambda x: x + 0.1, state.actor_params))

    @jax.jit
    def run(state):
        return jax.lax.scan(lambda s, _: acer.collect_step(s), state, None, length=STEPS)

    final, info = run(state)
    data = jax.tree.map(np.asarray, final.replay.data)  # [STEPS, NUM_ENVS, ...]; row = vector step (no wrap)
    means = np.asarray(acer.mean_action(state.actor_params, jnp.asarray(data.obs)))[..., 0]
    return {"data": data, "means": means, "info": info, "final": final, "n": n, "acer": acer, "hyper": hyper}


def test_collect_step_sustain_bookkeeping(collected):
    data, n = collected["data"], collected["n"]
    assert int(collected["final"].env_steps) == NUM_ENVS * STEPS
    assert int(collected["final"].replay.size) == STEPS
    ended = data.terminated | data.truncated
    assert ended.sum() > 1000
    # Independent hold-length bookkeeping in numpy: forced <=> episode start or hold of n reached.
    hold = np.zeros(NUM_ENVS, int)
    start = np.ones(NUM_ENVS, bool)
    for t in range(STEPS):
        expected_forced = start | (hold >= n)
        np.testing.assert_array_equal(data.forced[t], expected_forced)
        assert np.all(data.new[t][expected_forced])
        if t > 0:
            held = ~data.new[t]
            np.testing.assert_array_equal(data.action[t][held], data.action[t - 1][held])
        hold = np.where(data.new[t], 1, hold + 1)
        start = ended[t]
    assert hold.max() <= n
    # Stored p = 1 / E_t, E_t = 3 + (1 - 3) * (256 t) / 1e9.
    expected_p = 1.0 / (3.0 - 2.0 * NUM_ENVS * np.arange(STEPS) / 1e9)
    np.testing.assert_allclose(data.p, np.broadcast_to(expected_p[:, None], data.p.shape), rtol=1e-6)
    # At an episode end next_obs is the true final observation (step count = episode length), not the reset one.
    lengths = 5 + np.arange(NUM_ENVS) % 3
    np.testing.assert_array_equal(data.next_obs[..., 0][ended], np.broadcast_to(lengths, ended.shape)[ended])
    np.testing.assert_array_equal(data.terminated & data.truncated, False)


def test_collect_step_new_action_rate_and_independence(collected):
    data = collected["data"]
    free = ~data.forced
    draws = data.new[free]
    p = 1.0 / 3.0
    assert abs(draws.mean() - p) < 5 * math.sqrt(p * (1 - p) / draws.size)  # binomial SE
    # Pairs of envs (2i, 2i+1) at steps where neither is forced: independent Bernoulli(p), corr SE 1/sqrt(N).
    both = free[:, 0::2] & free[:, 1::2]
    x = data.new[:, 0::2][both].astype(float)
    y = data.new[:, 1::2][both].astype(float)
    assert abs(np.corrcoef(x, y)[0, 1]) < 5 / math.sqrt(x.size)
    assert np.unique(data.new.T, axis=0).shape[0] == NUM_ENVS


def test_collect_step_action_noise_and_log_prob(collected):
    data, means = collected["data"], collected["means"]
    new = data.new
    std = 0.4 / math.sqrt(3.0)  # sigma_0 / sqrt(min(E, n)) = 0.4 / sqrt(3) = 0.230940
    action = data.action[..., 0]
    z = (action[new] - means[new]) / std
    m = z.size
    # z ~ N(0, 1): sample mean SE = 1/sqrt(M); sample variance SE = sqrt(2/M).
    assert abs(z.mean()) < 5 / math.sqrt(m)
    assert abs(z.var() - 1.0) < 5 * math.sqrt(2.0 / m)
    # Stored log-density of a new action: -z^2/2 - log(std) - log(2 pi)/2.
    expected = -0.5 * z**2 - math.log(std) - 0.5 * math.log(2 * math.pi)
    np.testing.assert_allclose(data.log_prob[new], expected, rtol=1e-4, atol=1e-4)
    # The noise of different envs at the same step is uncorrelated (SE 1/sqrt(N) for independent pairs).
    zall = (action - means) / std
    both = new[:, 0::2] & new[:, 1::2]
    x, y = zall[:, 0::2][both], zall[:, 1::2][both]
    assert abs(np.corrcoef(x, y)[0, 1]) < 5 / math.sqrt(x.size)


def test_acer_schedule_by_hand(collected):
    acer, hyper = collected["acer"], collected["hyper"]
    hyper = hyper._replace(e0=jnp.float32(4.0), te=jnp.float32(1000.0))
    schedule = acer.schedule(jnp.asarray(500, jnp.int32), hyper)
    # E = 4 - 3 * 0.5 = 2.5; p = 0.4; std = 0.4 / sqrt(min(2.5, 4)) = 0.252982
    assert float(schedule.expected_hold) == pytest.approx(2.5)
    assert float(schedule.p) == pytest.approx(0.4)
    assert float(schedule.std) == pytest.approx(0.4 / math.sqrt(2.5), rel=1e-6)
    schedule = acer.schedule(jnp.asarray(2000, jnp.int32), hyper._replace(e0=jnp.float32(9.0), te=jnp.float32(1e5)))
    # E = 9 - 8 * 0.02 = 8.84 > n = 4: std = 0.4 / 2 = 0.2
    assert float(schedule.expected_hold) == pytest.approx(8.84, rel=1e-6)
    assert float(schedule.std) == pytest.approx(0.2, rel=1e-6)
