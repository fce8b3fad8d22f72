"""PPO (susacer_jax.algos.ppo): its loss formulas against hand-worked numbers and numpy loops, the target-KL early
stop, the running observation statistics, config errors, and a learning check on a real Brax task.

Expected numbers are worked out by hand (arithmetic in the comments) or by plain numpy loops written from the
definitions, never by calling the vectorised code under test.
"""

import csv

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import compose_config

import envs
from susacer_jax.algos import ppo
from susacer_jax.config import ConfigError
from susacer_jax.core import losses, normalization
from susacer_jax.core.distributions import gaussian_entropy
from susacer_jax.run.loop import train
from susacer_jax.run.plan import plan_run

# A PPO run that takes seconds: rollouts of 4 x 8 = 32 steps, 4 minibatches of 8, 2 epochs.
PPO_TINY = [
    "algo=ppo",
    "env=inverted_pendulum",
    "env.backend=generalized",
    "num_envs=4",
    "total_timesteps=256",
    "eval.interval=64",
    "eval.episodes=2",
    "env.episode_length=100",
    "algo.horizon=8",
    "algo.minibatch_size=8",
    "algo.epochs=2",
    "algo.hidden_sizes=[16,16]",
    "logger.progress=false",
]

# ---------------------------------------------------------------------------------------------------------------
# GAE
# ---------------------------------------------------------------------------------------------------------------


def _gae(rewards, values, final_values, terminated, truncated, gamma, lam):
    return np.asarray(
        losses.gae_advantages(
            jnp.asarray(rewards, jnp.float32),
            jnp.asarray(values, jnp.float32),
            jnp.asarray(final_values, jnp.float32),
            jnp.asarray(terminated, bool),
            jnp.asarray(truncated, bool),
            jnp.float32(gamma),
            jnp.float32(lam),
        )
    )


def test_gae_hand_worked_with_a_truncation_and_a_termination():
    # One environment, T = 5, gamma 0.9, lambda 0.5 (gamma lambda = 0.45):
    #  t  r  V(s_t)  V(final obs)  ends
    #  0  1  0.5     1.0 (=V(s_1))
    #  1  2  1.0     7.0           truncated: bootstrap from the true final observation's value 7
    #  2  3  1.5     2.0 (=V(s_3))
    #  3  4  2.0     9.0           terminated: bootstrap 0, V(final obs) ignored
    #  4  5  0.25    3.0           rollout end: bootstrap V(s_5) = 3
    # delta_4 = 5 + 0.9*3 - 0.25 = 7.45                    A_4 = 7.45
    # delta_3 = 4 + 0 - 2 = 2                              A_3 = 2          (cut: terminated)
    # delta_2 = 3 + 0.9*2 - 1.5 = 3.3                      A_2 = 3.3 + 0.45*2 = 4.2
    # delta_1 = 2 + 0.9*7 - 1 = 7.3                        A_1 = 7.3        (cut: truncated)
    # delta_0 = 1 + 0.9*1 - 0.5 = 1.4                      A_0 = 1.4 + 0.45*7.3 = 4.685
    out = _gae(
        [[1], [2], [3], [4], [5]],
        [[0.5], [1.0], [1.5], [2.0], [0.25]],
        [[1.0], [7.0], [2.0], [9.0], [3.0]],
        [[False], [False], [False], [True], [False]],
        [[False], [True], [False], [False], [False]],
        0.9,
        0.5,
    )
    np.testing.assert_allclose(out[:, 0], [4.685, 7.3, 4.2, 2.0, 7.45], rtol=1e-6)


def test_gae_matches_a_forward_numpy_sum_on_random_rollouts():
    # A_t = sum_{k>=0} (gamma lambda)^k delta_{t+k}, the sum running up to the episode's end or the rollout's end.
    rng = np.random.default_rng(0)
    steps, num_envs, gamma, lam = 12, 3, 0.97, 0.8
    rewards, values, final_values = rng.normal(size=(3, steps, num_envs))
    ends = rng.random((steps, num_envs)) < 0.2
    terminated = ends & (rng.random((steps, num_envs)) < 0.5)
    truncated = ends & ~terminated
    expected = np.zeros((steps, num_envs))
    for env in range(num_envs):
        for t in range(steps):
            total, k = 0.0, t
            while k < steps:
                bootstrap = 0.0 if terminated[k, env] else final_values[k, env]
                total += (gamma * lam) ** (k - t) * (rewards[k, env] + gamma * bootstrap - values[k, env])
                if ends[k, env]:
                    break
                k += 1
            expected[t, env] = total
    out = _gae(rewards, values, final_values, terminated, truncated, gamma, lam)
    np.testing.assert_allclose(out, expected, rtol=1e-5, atol=1e-5)


# ---------------------------------------------------------------------------------------------------------------
# clipped surrogate, value loss, KL estimate, entropy, advantage normalisation
# ---------------------------------------------------------------------------------------------------------------

RATIOS = np.array([0.5, 0.9, 1.1, 1.5, 1.0])
ADVANTAGES = np.array([1.0, -1.0, 2.0, -2.0, 0.5])


def test_clipped_surrogate_hand_worked():
    # eps 0.2: clip(r) = [0.8, 0.9, 1.1, 1.2, 1.0]
    # r A = [0.5, -0.9, 2.2, -3.0, 0.5]; clip(r) A = [0.8, -0.9, 2.2, -2.4, 0.5]
    # min = [0.5, -0.9, 2.2, -3.0, 0.5], mean = -0.7 / 5 = -0.14, loss = 0.14
    loss = losses.clipped_surrogate_loss(jnp.log(RATIOS), jnp.asarray(ADVANTAGES), jnp.float32(0.2))
    assert float(loss) == pytest.approx(0.14, rel=1e-5)


def test_clipped_surrogate_gradient_is_zero_where_the_clipped_term_is_chosen():
    # d(-r A / M)/d log r = -r A / M where min picks the unclipped term, 0 where it picks the clipped constant.
    # Ratios 1.3 with A > 0 and 0.7 with A < 0 are clipped (no gradient); the others are not.
    ratios = np.array([1.3, 0.7, 1.3, 0.7, 1.05])
    advantages = np.array([1.0, -1.0, -1.0, 1.0, 2.0])
    grad = jax.grad(losses.clipped_surrogate_loss)(
        jnp.log(jnp.asarray(ratios, jnp.float32)), jnp.asarray(advantages, jnp.float32), jnp.float32(0.2)
    )
    expected = np.where([False, False, True, True, True], -ratios * advantages / 5, 0.0)
    np.testing.assert_allclose(grad, expected, rtol=1e-5, atol=1e-7)


VALUES, OLD_VALUES, TARGETS = np.array([1.0, 2, 3, 10]), np.array([1.5, 2, 0, 0]), np.array([2.0, -2, 3, 0])


@pytest.mark.parametrize(
    "mode, clip, expected",
    [
        # squared errors [1, 16, 0, 100], each clipped at 10: [1, 10, 0, 10], mean 21/4
        ("loss", 10.0, 5.25),
        # V - V_old = [-0.5, 0, 3, 10] clipped to +-2: [-0.5, 0, 2, 2]; moved V = [1, 2, 2, 2];
        # (moved - R)^2 = [1, 16, 1, 4], mean 22/4
        ("delta", 2.0, 5.5),
        # no clipping: mean [1, 16, 0, 100] = 117/4
        ("loss", np.inf, 29.25),
        ("delta", np.inf, 29.25),
    ],
)
def test_clipped_value_loss_hand_worked(mode, clip, expected):
    loss = losses.clipped_value_loss(
        jnp.asarray(VALUES), jnp.asarray(OLD_VALUES), jnp.asarray(TARGETS), jnp.float32(clip), mode
    )
    assert float(loss) == pytest.approx(expected, rel=1e-6)


def test_approximate_kl_is_k3_and_estimates_the_gaussian_kl():
    log_ratio = np.log(RATIOS)
    expected = np.mean(RATIOS - 1 - log_ratio)  # (r - 1) - log r, by definition
    assert float(losses.approximate_kl(jnp.asarray(log_ratio))) == pytest.approx(expected, rel=1e-6)
    # Samples of pi_old = N(0, 1), pi = N(0.3, 1): KL(pi_old || pi) = 0.3^2 / 2 = 0.045. Tolerance: 5 standard
    # errors of the k3 samples' mean.
    x = np.random.default_rng(1).normal(size=200_000)
    log_r = -0.5 * (x - 0.3) ** 2 + 0.5 * x**2
    samples = np.expm1(log_r) - log_r
    tolerance = 5 * samples.std() / np.sqrt(samples.size)
    assert float(losses.approximate_kl(jnp.asarray(log_r))) == pytest.approx(0.045, abs=tolerance)


def test_gaussian_entropy_and_advantage_normalisation():
    # Entropy of N(., diag(e^-1, e^0.5)^2) = (-1 + 0.5) + 2 * 0.5 * log(2 pi e)
    log_std = jnp.array([-1.0, 0.5])
    assert float(gaussian_entropy(log_std)) == pytest.approx(-0.5 + np.log(2 * np.pi * np.e), rel=1e-6)
    # [1, 2, 3, 6]: mean 3, population std sqrt((4 + 1 + 0 + 9) / 4) = sqrt(3.5)
    out = losses.normalize_advantages(jnp.array([1.0, 2.0, 3.0, 6.0]))
    np.testing.assert_allclose(out, (np.array([1.0, 2, 3, 6]) - 3) / np.sqrt(3.5), rtol=1e-6)


# ---------------------------------------------------------------------------------------------------------------
# observation statistics
# ---------------------------------------------------------------------------------------------------------------


def test_running_moments_match_numpy_over_all_batches():
    rng = np.random.default_rng(2)
    batches = [rng.normal(3.0, 2.0, size=shape) for shape in [(5, 4, 3), (7, 3), (1, 2, 3)]]
    stats = normalization.init_stats(3)
    for batch in batches:
        stats = normalization.update_stats(stats, jnp.asarray(batch, jnp.float32))
    data = np.concatenate([b.reshape(-1, 3) for b in batches])
    # The initial statistics act as a pseudo-sample of weight c0 = 1e-4 with mean 0 and variance 1.
    c0, n = normalization.INITIAL_COUNT, data.shape[0]
    mean = data.sum(0) / (n + c0)
    var = (c0 * (1.0 + mean**2) + ((data - mean) ** 2).sum(0)) / (n + c0)
    np.testing.assert_allclose(stats.mean, mean, rtol=1e-5)
    np.testing.assert_allclose(stats.var, var, rtol=1e-5)
    assert float(stats.count) == pytest.approx(n + c0)
    # And the moments of the data alone, to the pseudo-count's precision.
    np.testing.assert_allclose(stats.var, data.var(0), rtol=1e-4)
    obs = jnp.asarray([[3.0, 100.0, -100.0]])
    expected = np.clip((np.asarray(obs) - mean) / np.sqrt(var + normalization.EPS), -10, 10)
    np.testing.assert_allclose(normalization.normalize(stats, obs), expected, rtol=1e-5, atol=1e-6)


# ---------------------------------------------------------------------------------------------------------------
# the agent: evaluation normalises as training, target-KL early stop
# ---------------------------------------------------------------------------------------------------------------


def _agent(*overrides):
    cfg = compose_config(*PPO_TINY, *overrides)
    plan = plan_run(cfg)
    env = envs.make(cfg.env.name, cfg.env.backend, cfg.num_envs, cfg.env.episode_length)
    return ppo.make_ppo(env, plan.algo), plan


def test_mean_action_uses_the_observation_statistics_in_actor_params():
    agent, plan = _agent("algo.normalize_obs=true")
    state = agent.init(jax.random.PRNGKey(0), plan.hyper)
    stats = normalization.RunningStats(jnp.array([0.5, -1.0, 2.0, 0.0]), jnp.array([4.0, 1.0, 0.25, 9.0]),
                                       jnp.float32(10.0))
    params = state.actor_params._replace(obs_stats=stats)
    obs = jnp.array([[1.0, 1.0, 1.0, 1.0]])
    scaled = (obs - stats.mean) / jnp.sqrt(stats.var + normalization.EPS)  # [0.25, 2, -2, 1/3]
    np.testing.assert_allclose(agent.mean_action(params, obs), agent.policy.apply(params.policy, scaled), rtol=1e-6)


def _constant_kl_batch(agent, state, kl_per_sample):
    """A batch from the current policy whose behaviour log-probs are shifted so that every sample's log ratio is c
    with (e^c - 1) - c = kl_per_sample (c < 0), i.e. the approximate KL of every minibatch is kl_per_sample."""
    # Solve e^c - 1 - c = k for c < 0 by Newton's method, in numpy.
    c = -1.0
    for _ in range(50):
        c -= (np.expm1(c) - c - kl_per_sample) / np.expm1(c)
    size = agent.config.num_envs * agent.config.horizon
    obs = jax.random.normal(jax.random.PRNGKey(3), (size, agent.env.obs_size))
    action = jax.random.normal(jax.random.PRNGKey(4), (size, agent.env.action_size))
    mean = agent.mean_action(state.actor_params, obs)
    from susacer_jax.core.distributions import gaussian_log_prob

    log_prob = gaussian_log_prob(action, mean, jnp.exp(state.actor_params.log_std)) - c
    zeros = jnp.zeros((size,))
    advantage = jax.random.normal(jax.random.PRNGKey(5), (size,))
    return ppo.Batch(obs, action, log_prob, zeros, advantage, advantage)


@pytest.mark.parametrize(
    "kl_over_target, lr, applied",
    [
        (1.2, 1e-12, 1.0),  # KL stays at 1.2 x target < 1.5 x target: every step applied
        (2.0, 1e-12, 0.0),  # KL 2 x target > 1.5 x target from the first minibatch: nothing applied
    ],
)
def test_kl_early_stop_uses_one_and_a_half_target(kl_over_target, lr, applied):
    agent, plan = _agent(f"algo.lr={lr}", "algo.target_kl=0.01")
    state = agent.init(jax.random.PRNGKey(0), plan.hyper)
    batch = _constant_kl_batch(agent, state, kl_over_target * 0.01)
    new_state, metrics = jax.jit(agent.learn)(state, batch)
    assert float(metrics["update_fraction"]) == applied
    assert int(new_state.updates) == agent.config.updates_per_cycle  # scheduled steps, skipped ones included
    # Adam's moments move with every applied step (the parameters hardly move at lr 1e-12).
    unchanged = jax.tree.map(lambda a, b: bool(jnp.all(a == b)), state.opt_state, new_state.opt_state)
    assert all(jax.tree.leaves(unchanged)) == (applied == 0.0)


def test_kl_early_stop_skips_every_step_after_the_first_one_above_the_threshold():
    # The rollout's policy is the current one (KL 0 at the first minibatch: applied); a large learning rate then
    # moves the policy so far that the second minibatch's KL exceeds 1.5 x 1e-6: it and all later steps are
    # skipped, so exactly 1 of the 2 epochs x 4 minibatches is applied. Without a target every step is applied.
    agent, plan = _agent("algo.lr=0.05", "algo.target_kl=1e-6")
    state = agent.init(jax.random.PRNGKey(0), plan.hyper)
    batch = _constant_kl_batch(agent, state, 0.0)
    _, metrics = jax.jit(agent.learn)(state, batch)
    assert float(metrics["update_fraction"]) == pytest.approx(1 / agent.config.updates_per_cycle)
    no_target = state._replace(hyper=state.hyper._replace(target_kl=jnp.float32(np.inf)))
    _, metrics = jax.jit(agent.learn)(no_target, batch)
    assert float(metrics["update_fraction"]) == 1.0


# ---------------------------------------------------------------------------------------------------------------
# config
# ---------------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "override, field",
    [
        ("algo.horizon=0", "algo.horizon"),
        ("algo.minibatch_size=5", "algo.minibatch_size"),  # does not divide 4 x 8 = 32
        ("algo.minibatch_size=64", "algo.minibatch_size"),  # larger than the rollout
        ("algo.epochs=0", "algo.epochs"),
        ("algo.lr=0", "algo.lr"),
        ("algo.clip=-0.2", "algo.clip"),
        ("algo.gae_lambda=1.5", "algo.gae_lambda"),
        ("algo.gamma=0", "algo.gamma"),
        ("algo.target_kl=-0.01", "algo.target_kl"),
        ("algo.value_clip=0", "algo.value_clip"),
        ("algo.value_clip_mode=huber", "algo.value_clip_mode"),
        ("algo.entropy_coef=-1", "algo.entropy_coef"),
        ("algo.normalize_obs=maybe", "algo.normalize_obs"),
        ("algo.lr_schedule=cosine", "algo.lr_schedule"),
        ("algo.max_grad_norm=0", "algo.max_grad_norm"),
        ("algo.hidden_sizes=[]", "algo.hidden_sizes"),
    ],
)
def test_bad_ppo_config_is_one_line_naming_the_field(override, field):
    with pytest.raises(ConfigError) as error:
        plan_run(compose_config(*PPO_TINY, override))
    message = str(error.value)
    assert message.startswith(field) and "\n" not in message


def test_ppo_plan_needs_no_replay_fields_and_rounds_to_whole_rollouts():
    # eval.interval 100 with rollouts of 4 x 8 = 32 steps -> 4 rollouts (128 steps) per evaluation interval;
    # total 256 -> 2 chunks. Nulls disable the KL stop and the value clip (inf).
    plan = plan_run(compose_config(*PPO_TINY, "eval.interval=100", "algo.target_kl=null", "algo.value_clip=null"))
    assert (plan.cycles_per_chunk, plan.steps_per_chunk, plan.num_chunks, plan.env_steps) == (4, 128, 2, 256)
    assert (plan.algo.vector_steps_per_cycle, plan.algo.num_minibatches, plan.algo.updates_per_cycle) == (8, 4, 8)
    assert np.isinf(plan.hyper.target_kl) and np.isinf(plan.hyper.value_clip)


@pytest.mark.parametrize("env_name", ["ant", "halfcheetah", "hopper", "walker2d"])
def test_paper_experiment_sets_the_papers_ppo_settings(env_name):
    cfg = compose_config(f"experiment=paper_{env_name}", "algo=ppo")
    plan = plan_run(cfg)
    assert (plan.algo.horizon, plan.algo.minibatch_size, plan.algo.epochs) == (2048, 64, 10)
    assert plan.algo.value_clip_mode == "loss" and cfg.num_envs == 1
    hyper = {k: float(v) for k, v in plan.hyper._asdict().items()}
    assert hyper == pytest.approx({"lr": 3e-4, "clip": 0.2, "gae_lambda": 0.95, "gamma": 0.99, "target_kl": 0.01,
                                   "value_clip": 10.0, "entropy_coef": 0.0})
    assert plan.steps_per_chunk == 30720  # 15 rollouts of 2048 steps: the first whole number >= 3e4


# ---------------------------------------------------------------------------------------------------------------
# end to end
# ---------------------------------------------------------------------------------------------------------------

# Every option on; the sweep test below uses the same static settings, so its single run reuses this compilation.
TINY_FULL = [*PPO_TINY, "algo.normalize_obs=true", "algo.value_clip=10"]



def test_tiny_ppo_run_writes_the_run_folder(tmp_path):
    summary = train(compose_config(*TINY_FULL, "algo.target_kl=0.01"), tmp_path, log=lambda *_: None)
    assert summary["env_steps"] == 256 and summary["updates"] == 8 * 8  # 8 rollouts x 2 epochs x 4 minibatches
    with open(tmp_path / "evaluations.csv") as f:
        assert [int(row["step"]) for row in csv.DictReader(f)] == [0, 64, 128, 192, 256]
    with open(tmp_path / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    assert {"policy_loss", "value_loss", "approx_kl", "update_fraction", "action_std"} <= set(rows[0])


# Inverted pendulum (return = steps the pole stays up, at most 1000). In a trial run (seed 0) the evaluation
# return was 190, 272, 262, 228, 428, 842, 1000, 1000 at 5k..41k steps; the check asks for >= 500 in the best of
# the last three evaluations, and the untrained policy to fall quickly.
LEARNING = [
    "algo=ppo",
    "env=inverted_pendulum",
    "env.backend=generalized",
    "num_envs=16",
    # 6e4 steps: a seed's run differs between CPUs of other vector extensions (their float roundings differ); on an
    # AVX-512 one it stayed under 500 at 4e4 steps (its last three 422, 374, 423) and reaches 903 at 6e4.
    "total_timesteps=60000",
    "eval.interval=5000",
    "algo.horizon=64",
    "algo.minibatch_size=128",
    "algo.epochs=10",
    "logger.progress=false",
]


@pytest.mark.slow  # a learning check: .ci/run runs it after the default test command
def test_ppo_learns_inverted_pendulum(tmp_path):
    train(compose_config(*LEARNING), tmp_path, log=lambda *_: None)
    with open(tmp_path / "evaluations.csv") as f:
        returns = [float(row["return_mean"]) for row in csv.DictReader(f)]
    assert returns[0] < 200
    assert max(returns[-3:]) >= 500, returns


def test_ppo_sweep_point_equals_the_single_run(tmp_path):
    # Two points differing in swept numbers (seed, lr, clip, target_kl) as one vmapped program; the second equals
    # its single run up to vmap's float rounding (tests/test_sweep.py explains the tolerance). The KL stop is on,
    # so its per-point masking runs under vmap.
    from test_sweep import assert_same_run

    from susacer_jax import sweep

    points = [["seed=0", "algo.lr=3e-4", "algo.clip=0.2", "algo.target_kl=0.01"],
              ["seed=1", "algo.lr=1e-3", "algo.clip=0.1", "algo.target_kl=0.02"]]
    configs = [compose_config(*TINY_FULL, *p) for p in points]
    train(configs[1], tmp_path / "single", log=lambda *_: None)
    dirs = [tmp_path / "grid" / str(i) for i in range(len(points))]
    logs = []
    sweep.run_sweep(configs, dirs, None, log=logs.append)
    assert logs[0] == "sweep | 2 points as one vectorised program"
    assert_same_run(dirs[1], tmp_path / "single")
    with pytest.raises(AssertionError):
        assert_same_run(dirs[0], dirs[1])


def test_linear_lr_schedule_anneals_over_the_budgets_rollouts_and_steps_with_it():
    # PPO_TINY: rollouts of 4 envs x 8 steps = 32 env steps, total_timesteps 256 -> R = 8 rollouts
    agent, plan = _agent("algo.lr_schedule=linear", "algo.target_kl=null")
    assert agent.config.anneal_rollouts == 8
    lr = float(plan.hyper.lr)
    cycle = jax.jit(agent.cycle)
    state = agent.init(jax.random.PRNGKey(0), plan.hyper)
    seen, states = [], []
    for _ in range(10):
        states.append(state)
        state, metrics = cycle(state)
        seen.append(float(metrics["lr"]))
    expected = [lr * max(1 - r / 8, 1 / 8) for r in range(10)]  # the last planned rollout and later: lr / 8
    np.testing.assert_allclose(seen, expected, rtol=1e-6)
    # The step really is taken with it: rollout 4 (lr / 2) equals a constant-rate agent's at lr / 2.
    constant, _ = _agent("algo.lr_schedule=constant", "algo.target_kl=null")
    assert constant.config.anneal_rollouts == 0
    half = states[4]._replace(hyper=states[4].hyper._replace(lr=jnp.float32(lr / 2)))
    ours, _ = cycle(states[4])
    theirs, _ = jax.jit(constant.cycle)(half)
    for a, b in zip(jax.tree.leaves(ours.actor_params), jax.tree.leaves(theirs.actor_params), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-8)
    full, _ = jax.jit(constant.cycle)(states[4])
    assert not np.allclose(jax.tree.leaves(full.actor_params)[0], jax.tree.leaves(ours.actor_params)[0])
