"""SAC / SusSAC (susacer_jax/algos/sac.py, sac_losses.py): every loss against a numpy reference on a fixed small
batch, the tanh-Gaussian density, the wiring of one update against a numpy forward pass of the same networks, the
uniform transition sampler, the config checks and the registry."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import TINY, compose_config

from susacer_jax import algos
from susacer_jax.algos import sac
from susacer_jax.config import ConfigError
from susacer_jax.core import replay, sac_losses
from susacer_jax.core.distributions import tanh_gaussian_sample
from susacer_jax.run.plan import plan_run

# A fixed batch of B = 4 transitions: twin Q values at (s', a'), log-densities, flags.
REWARD = np.array([1.0, -2.0, 0.5, 3.0], np.float32)
TERMINATED = np.array([False, True, False, False])
NEXT_Q = np.array([[2.0, 1.5], [4.0, 5.0], [-1.0, -0.5], [0.0, 0.25]], np.float32)
NEXT_LOG_PROB = np.array([-1.0, 0.5, 2.0, -0.25], np.float32)
ALPHA, GAMMA, SCALE = 0.2, 0.9, 0.1


def test_soft_q_target_matches_numpy_and_a_hand_value():
    target = sac_losses.soft_q_target(
        jnp.asarray(REWARD), jnp.asarray(TERMINATED), jnp.asarray(NEXT_Q), jnp.asarray(NEXT_LOG_PROB), ALPHA, GAMMA,
        SCALE)
    expected = [SCALE * r + (0.0 if t else GAMMA * (min(q) - ALPHA * lp))
                for r, t, q, lp in zip(REWARD, TERMINATED, NEXT_Q, NEXT_LOG_PROB, strict=True)]
    np.testing.assert_allclose(target, expected, rtol=1e-6)
    # By hand, transition 0: 0.1 * 1 + 0.9 * (min(2, 1.5) - 0.2 * (-1)) = 0.1 + 0.9 * 1.7 = 1.63; 1 terminated: -0.2.
    assert float(target[0]) == pytest.approx(1.63, rel=1e-6)
    assert float(target[1]) == pytest.approx(-0.2, rel=1e-6)
    # No gradient flows into the target.
    grad = jax.grad(lambda q: jnp.sum(sac_losses.soft_q_target(
        jnp.asarray(REWARD), jnp.asarray(TERMINATED), q, jnp.asarray(NEXT_LOG_PROB), ALPHA, GAMMA, SCALE)))(
        jnp.asarray(NEXT_Q))
    assert np.all(np.asarray(grad) == 0)


def test_critic_loss_matches_numpy():
    q = np.array([[1.0, 2.0], [0.0, -1.0], [3.0, 3.5], [0.5, 0.0]], np.float32)
    target = np.array([1.5, 0.5, 2.0, 0.0], np.float32)
    expected = 0.5 * (np.mean((q[:, 0] - target) ** 2) + np.mean((q[:, 1] - target) ** 2))
    assert float(sac_losses.critic_loss(jnp.asarray(q), jnp.asarray(target))) == pytest.approx(expected, rel=1e-6)
    # By hand: critic 0 errors (-.5, -.5, 1, .5) -> mean sq 0.4375; critic 1 (.5, -1.5, 1.5, 0) -> 1.1875.
    assert expected == pytest.approx(0.5 * (0.4375 + 1.1875))
    # Gradient wrt Q_i(b): (Q_i(b) - y_b) / B.
    grad = jax.grad(sac_losses.critic_loss)(jnp.asarray(q), jnp.asarray(target))
    np.testing.assert_allclose(grad, (q - target[:, None]) / 4, rtol=1e-6)


def test_actor_loss_matches_numpy():
    log_prob = np.array([-1.0, 0.0, 2.0, 0.5], np.float32)
    q = np.array([[1.0, 2.0], [0.0, -1.0], [3.0, 3.5], [0.5, 0.0]], np.float32)
    expected = np.mean(ALPHA * log_prob - q.min(axis=1))
    value = sac_losses.actor_loss(jnp.asarray(log_prob), jnp.asarray(q), ALPHA)
    assert float(value) == pytest.approx(expected, rel=1e-6)
    # By hand: mean(-0.2 - 1, 0 + 1, 0.4 - 3, 0.1 - 0) = mean(-1.2, 1, -2.6, 0.1) = -0.675.
    assert expected == pytest.approx(-0.675)


def test_temperature_loss_and_its_gradient_match_numpy():
    log_prob = np.array([-1.0, 0.0, 2.0, 0.5], np.float32)
    log_alpha, target_entropy = math.log(0.5), -2.0
    expected = np.mean(0.5 * (-log_prob - target_entropy))  # 0.5 * mean(3, 2, 0, 1.5) = 0.8125
    value, (grad_alpha, grad_log_prob) = jax.value_and_grad(sac_losses.temperature_loss, argnums=(0, 1))(
        jnp.asarray(log_alpha), jnp.asarray(log_prob), target_entropy)
    assert float(value) == pytest.approx(expected, rel=1e-6) and expected == pytest.approx(0.8125)
    # d/dlog_alpha = alpha * mean(-log_prob - target): positive (lower alpha) when the entropy exceeds the target.
    assert float(grad_alpha) == pytest.approx(expected, rel=1e-6)
    assert np.all(np.asarray(grad_log_prob) == 0)  # the policy gets no gradient from the temperature loss
    # Entropy estimate 5 above a target of -2: gradient 1 * (5 + 2) = 7 > 0, so descent lowers alpha; entropy 1 below
    # a target of 3: gradient -2 < 0, descent raises alpha.
    high_entropy = jax.grad(sac_losses.temperature_loss)(jnp.asarray(0.0), jnp.full(4, -5.0), -2.0)
    assert float(high_entropy) == pytest.approx(7.0)
    low_entropy = jax.grad(sac_losses.temperature_loss)(jnp.asarray(0.0), jnp.full(4, -1.0), 3.0)
    assert float(low_entropy) == pytest.approx(-2.0)


def test_polyak_matches_numpy():
    target = {"w": np.array([1.0, 2.0], np.float32), "b": np.array(4.0, np.float32)}
    online = {"w": np.array([3.0, -2.0], np.float32), "b": np.array(0.0, np.float32)}
    out = sac_losses.polyak(target, online, 0.25)
    np.testing.assert_allclose(out["w"], [1.5, 1.0])
    np.testing.assert_allclose(out["b"], 3.0)


def test_tanh_gaussian_log_prob_matches_numpy():
    key = jax.random.PRNGKey(3)
    mean = np.array([[0.3, -1.0], [2.0, 0.0], [0.0, 0.5]], np.float32)
    log_std = np.array([[-0.5, 0.2], [0.0, -1.0], [1.0, -2.0]], np.float32)
    action, log_prob = tanh_gaussian_sample(key, jnp.asarray(mean), jnp.asarray(log_std))
    eps = np.asarray(jax.random.normal(key, mean.shape), np.float64)  # the draw the sample used
    std = np.exp(log_std.astype(np.float64))
    u = mean + std * eps
    normal = -0.5 * eps**2 - np.log(std) - 0.5 * np.log(2 * np.pi)
    expected = np.sum(normal - np.log(1 - np.tanh(u) ** 2), axis=1)
    np.testing.assert_allclose(action, np.tanh(u), rtol=1e-5)
    np.testing.assert_allclose(log_prob, expected, rtol=1e-5, atol=1e-5)
    # Far in the tail tanh(u) rounds to 1 in float32, where the naive log(1 - tanh^2) is -inf; ours stays exact:
    # log(1 - tanh(u)^2) = log 4 - 2u - 2 log(1 + e^-2u) ~ log 4 - 2u for u = 20 (the Gaussian part: mean 20, std 1).
    _, far = tanh_gaussian_sample(key, jnp.full((1, 1), 20.0), jnp.zeros((1, 1)))
    eps0 = float(jax.random.normal(key, (1, 1))[0, 0])
    u0 = 20.0 + eps0
    assert float(far[0]) == pytest.approx(-0.5 * eps0**2 - 0.5 * math.log(2 * math.pi) - (math.log(4) - 2 * u0),
                                          rel=1e-5)


def _numpy_mlp(params, x):
    """A numpy forward pass of networks.MLP (relu hidden layers, linear output) from its Flax params."""
    layers = params["params"]
    names = sorted(layers, key=lambda k: int(k.split("_")[1]))
    for i, name in enumerate(names):
        x = x @ np.asarray(layers[name]["kernel"], np.float64) + np.asarray(layers[name]["bias"], np.float64)
        if i < len(names) - 1:
            x = np.maximum(x, 0.0)
    return x


def _numpy_actor(params, obs):
    out = _numpy_mlp({"params": params["params"]["MLP_0"]}, obs)
    mean, log_std = np.split(out, 2, axis=-1)
    return mean, np.clip(log_std, -5.0, 2.0)


def _numpy_twin_q(params, obs, action):
    x = np.concatenate([obs, action], axis=-1)
    return np.concatenate([_numpy_mlp({"params": params["params"][f"MLP_{i}"]}, x) for i in (0, 1)], axis=-1)


def _numpy_tanh_sample(key, mean, log_std):
    eps = np.asarray(jax.random.normal(key, mean.shape), np.float64)
    std = np.exp(log_std)
    u = mean + std * eps
    log_prob = np.sum(-0.5 * eps**2 - log_std - 0.5 * np.log(2 * np.pi) - np.log(1 - np.tanh(u) ** 2), axis=-1)
    return np.tanh(u), log_prob


def test_update_losses_match_a_numpy_forward_pass():
    """The agent's losses on one batch, recomputed in numpy from the same parameters and noise: the target critic
    (not the online one) and the next observation (the true final observation) make the target, terminated stops
    the bootstrap, the reward is scaled, the actor sees the online critic at a fresh reparameterised draw."""
    obs_dim, action_dim, batch = 3, 2, 5
    spec = type("Spec", (), {"action_size": action_dim, "num_envs": 1})()  # the update needs no environment
    agent = sac.make_sac(spec, sac.SacConfig(hidden_sizes=(8, 8), batch_size=batch))
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(batch, obs_dim)).astype(np.float32)
    data = replay.Transition(
        obs=jnp.asarray(obs),
        action=jnp.asarray(rng.uniform(-1, 1, (batch, action_dim)), jnp.float32),
        reward=jnp.asarray(rng.normal(size=batch), jnp.float32),
        terminated=jnp.asarray([False, True, False, False, True]),
        truncated=jnp.asarray([True, False, False, False, False]),
        next_obs=jnp.asarray(rng.normal(size=(batch, obs_dim)), jnp.float32),
        new=jnp.ones(batch, bool), forced=jnp.zeros(batch, bool), log_prob=jnp.zeros(batch), p=jnp.ones(batch),
    )
    actor_params = agent.actor.init(jax.random.PRNGKey(1), data.obs)
    critic_params = agent.critic.init(jax.random.PRNGKey(2), data.obs, data.action)
    target_params = agent.critic.init(jax.random.PRNGKey(3), data.obs, data.action)  # differs from the online one
    hyper = sac.make_hyper(e0=1, te=0, actor_lr=1e-3, critic_lr=1e-3, alpha_lr=1e-3, tau=0.005, gamma=0.95,
                           reward_scale=0.5)
    log_alpha = jnp.log(0.3)
    state = sac.TrainState(actor_params, critic_params, target_params, log_alpha, *[None] * 10, hyper)
    key = jax.random.PRNGKey(7)
    _, _, alpha_grad, metrics = agent.gradients(state, data, key)

    np_data = jax.tree.map(lambda x: np.asarray(x, np.float64), data)
    next_key, now_key = jax.random.split(key)
    next_action, next_log_prob = _numpy_tanh_sample(next_key, *_numpy_actor(actor_params, np_data.next_obs))
    next_q = _numpy_twin_q(target_params, np_data.next_obs, next_action)
    target = 0.5 * np_data.reward + 0.95 * (1 - np_data.terminated) * (next_q.min(1) - 0.3 * next_log_prob)
    q = _numpy_twin_q(critic_params, np_data.obs, np_data.action)
    critic_loss = 0.5 * np.sum(np.mean((q - target[:, None]) ** 2, axis=0))
    action, log_prob = _numpy_tanh_sample(now_key, *_numpy_actor(actor_params, np_data.obs))
    actor_loss = np.mean(0.3 * log_prob - _numpy_twin_q(critic_params, np_data.obs, action).min(1))
    temperature_loss = np.mean(0.3 * (-log_prob + action_dim))
    assert float(metrics["critic_loss"]) == pytest.approx(critic_loss, rel=1e-4)
    assert float(metrics["actor_loss"]) == pytest.approx(actor_loss, rel=1e-4)
    assert float(metrics["alpha_loss"]) == pytest.approx(temperature_loss, rel=1e-4)
    assert float(alpha_grad) == pytest.approx(temperature_loss, rel=1e-4)  # d/dlog_alpha of alpha * c is alpha * c
    assert float(metrics["entropy"]) == pytest.approx(-np.mean(log_prob), rel=1e-4)
    # With the online critic in the target the loss would differ (the test can tell the two apart).
    wrong = _numpy_twin_q(critic_params, np_data.next_obs, next_action)
    wrong_target = 0.5 * np_data.reward + 0.95 * (1 - np_data.terminated) * (wrong.min(1) - 0.3 * next_log_prob)
    assert abs(0.5 * np.sum(np.mean((q - wrong_target[:, None]) ** 2, axis=0)) - critic_loss) > 1e-3


def test_sample_transitions_is_uniform_over_stored_steps():
    """Capacity 5, 3 envs: after 4 writes (not full) and after 7 (wrapped), every stored (row, env) is drawn with
    probability 1 / (size * num_envs); chi-square with fixed seeds, and no unwritten row is ever drawn."""
    def step(g):
        return replay.Transition(
            obs=jnp.stack([jnp.full(3, g, jnp.float32), jnp.arange(3.0)], axis=1), action=jnp.zeros((3, 1)),
            reward=jnp.full(3, float(g)), terminated=jnp.zeros(3, bool), truncated=jnp.zeros(3, bool),
            next_obs=jnp.zeros((3, 2)), new=jnp.zeros(3, bool), forced=jnp.zeros(3, bool), log_prob=jnp.zeros(3),
            p=jnp.ones(3))

    sample = jax.jit(replay.sample_transitions, static_argnums=2)
    for writes, stored in ((4, range(4)), (7, range(2, 7))):
        buffer = replay.init_replay(5, step(0))
        for g in range(writes):
            buffer = replay.add(buffer, step(g))
        draws = 60_000
        batch = sample(buffer, jax.random.PRNGKey(writes), draws)
        cells = [(g, e) for g in stored for e in range(3)]
        counts = np.zeros(len(cells))
        pairs = np.stack([np.asarray(batch.obs[:, 0]), np.asarray(batch.obs[:, 1])], 1).astype(int)
        index = {c: i for i, c in enumerate(cells)}
        for g, e in pairs:
            counts[index[(g, e)]] += 1  # a KeyError here would mean an unstored step was drawn
        assert np.array_equal(np.asarray(batch.reward), pairs[:, 0])  # fields of one draw come from one step
        expected = draws / len(cells)
        chi2 = np.sum((counts - expected) ** 2 / expected)
        # 11 or 14 degrees of freedom: the 0.999 quantile is 31.3 / 36.1.
        assert chi2 < 36.1, (writes, counts)


@pytest.mark.parametrize(
    "override, field",
    [("algo.tau=0", "algo.tau"), ("algo.tau=1.5", "algo.tau"), ("algo.alpha_lr=0", "algo.alpha_lr"),
     ("algo.reward_scale=-1", "algo.reward_scale"), ("algo.hold_limit=0", "algo.hold_limit"),
     ("algo.init_alpha=0", "algo.init_alpha"), ("algo.actor_lr=0", "algo.actor_lr"), ("algo.gamma=2", "algo.gamma"),
     ("algo.batch_size=5000", "algo.batch_size"), ("algo.updates_per_step=0.3", "algo.updates_per_step"),
     ("algo.e0=0.5", "algo.e0"), ("algo.target_entropy=abc", "algo.target_entropy")],
)
def test_bad_sac_config_is_one_line_naming_the_field(override, field):
    with pytest.raises(ConfigError) as error:
        plan_run(compose_config(*TINY, "algo=sussac", override))
    assert str(error.value).startswith(field) and "\n" not in str(error.value)


def test_sac_requires_e0_one_and_unknown_algo_lists_every_name():
    with pytest.raises(ConfigError, match=r"^algo\.e0=2\.0 must be 1 for algo=sac"):
        plan_run(compose_config(*TINY, "algo=sac", "algo.e0=2"))
    with pytest.raises(ConfigError) as error:
        plan_run(compose_config(*TINY, "algo.name=nosuch"))
    assert str(error.value) == f"algo.name='nosuch' is not one of: {', '.join(algos.REGISTRY)}"
    assert {"susacer", "acer", "sussac", "sac"} <= set(algos.REGISTRY)


def test_registry_plans_and_swept_keys():
    plan = plan_run(compose_config(*TINY, "algo=sussac", "algo.updates_per_step=2"))
    assert plan.algo_name == "sussac" and isinstance(plan.algo, sac.SacConfig)
    assert (plan.algo.updates_per_cycle, plan.algo.vector_steps_per_cycle) == (8, 1)  # shared cycle_shape
    assert float(plan.hyper.e0) == 4.0 and float(plan.hyper.tau) == pytest.approx(0.005)
    assert algos.swept_keys("sac") == ("seed", "algo.e0", "algo.te", "algo.actor_lr", "algo.critic_lr",
                                       "algo.alpha_lr", "algo.tau", "algo.gamma", "algo.reward_scale")
    assert algos.swept_keys("acer")[:3] == ("seed", "algo.e0", "algo.te") and "algo.b" in algos.swept_keys("acer")


@pytest.mark.parametrize("env_name, scale, e0, te", [("ant", 1, 4, 3e4), ("halfcheetah", 0.1, 4, 3e5),
                                                      ("hopper", 0.03, 2, 3e5), ("walker2d", 30, 2, 1e5)])
def test_paper_experiment_sets_the_papers_sac_settings(env_name, scale, e0, te):
    # docs/algorithm.md ("The paper's PyBullet protocol"), configs/protocol/: tau 0.005, batch 256, memory 1e6,
    # start 1e4, one update per step, reward scale per env; SusSAC takes the paper's best SusACER schedule for the env.
    for algo in ("sac", "sussac"):
        cfg = compose_config(f"experiment=paper_{env_name}", f"algo={algo}")
        assert (cfg.env.backend, cfg.num_envs, cfg.total_timesteps) == ("pybullet", 1, 3e6)
        a = cfg.algo
        assert (a.name, a.tau, a.batch_size, a.buffer_size, a.learning_starts, a.updates_per_step) == (
            algo, 0.005, 256, 1e6, 1e4, 1.0)
        assert a.reward_scale == scale and list(a.hidden_sizes) == [256, 256] and a.activation == "relu"
        assert (a.e0, a.te) == ((e0, te) if algo == "sussac" else (1, 0))
        plan_run(cfg)  # a valid plan
