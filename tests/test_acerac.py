"""ACERAC (susacer_jax/algos/acerac.py): its config checks, the window sampler worked by hand, the AR(1) noise of a
real collection and the noises stored beside the replay buffer, the importance weight at the collecting actor,
finer control (env.time_scale), the paper's protocol files, tiny runs on Brax and PyBullet, and a learning check
(slow)."""

import csv
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import QUIET, TINY, compose_config

from susacer_jax.algos import acerac
from susacer_jax.config import ConfigError
from susacer_jax.core import replay
from susacer_jax.run.loop import train
from susacer_jax.run.plan import build_agent, make_env, plan_run
from susacer_jax.time_scale import scaled_config

ACERAC = [*TINY, "algo=acerac"]


def _agent(*overrides):
    cfg = compose_config(*overrides)
    plan = plan_run(cfg)
    return build_agent(plan, make_env(cfg, cfg.num_envs)), plan


# ---- config ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("field, bad", [("alpha", "1.0"), ("alpha", "1.5"), ("alpha", "-0.1"), ("n", "0"),
                                        ("n", "1.5"), ("bound_penalty", "-0.1"), ("sigma", "0"), ("sigma", "-1"),
                                        ("b", "0"), ("gamma", "1.5")])
def test_bad_input_is_one_line_naming_the_field(field, bad):
    with pytest.raises(ConfigError, match=rf"^algo\.{field}=") as error:
        plan_run(compose_config(*ACERAC, f"algo.{field}={bad}"))
    assert "\n" not in str(error.value)


def test_the_swept_fields_and_the_static_ones():
    plan = plan_run(compose_config(*ACERAC, "algo.alpha=0.7", "algo.n=3"))
    assert isinstance(plan.hyper, acerac.Hyper) and isinstance(plan.algo, acerac.AceracConfig)
    assert set(acerac.Hyper._fields) == {"alpha", "sigma", "actor_lr", "critic_lr", "b", "gamma", "bound_penalty"}
    assert float(plan.hyper.alpha) == pytest.approx(0.7) and plan.algo.n == 3
    assert plan.algo.adam_eps == 1e-7


@pytest.mark.parametrize("env", ["ant", "halfcheetah", "hopper", "walker2d"])
def test_the_paper_protocol_has_the_published_settings(env):
    cfg = compose_config(f"experiment=paper_{env}", "algo=acerac")
    plan = plan_run(cfg)
    assert (cfg.num_envs, cfg.env.backend, cfg.algo.updates_per_step) == (1, "pybullet", 1.0)
    assert plan.algo.n == 2 and plan.algo.batch_size == 256 and plan.algo.learning_starts == 10_000
    assert plan.algo.capacity_per_env == 1_000_000 and plan.algo.hidden_sizes == (256, 256)
    published = {"alpha": 0.5, "sigma": 0.4, "b": 2.0, "bound_penalty": 0.1, "actor_lr": 1e-5, "critic_lr": 1e-4,
                 "gamma": 0.99}
    assert {k: float(getattr(plan.hyper, k)) for k in published} == pytest.approx(published)


# ---- finer control --------------------------------------------------------------------------------------------

K = 3


def test_finer_control_keeps_the_noise_correlation_and_the_window_in_seconds():
    cfg = compose_config(*ACERAC, f"env.time_scale={K}")
    scaled = scaled_config(cfg)
    assert scaled.algo.alpha == pytest.approx(0.5 ** (1 / K), rel=1e-12)  # alpha^k per env step of the env's own
    assert scaled.algo.n == 2 * K and scaled.algo.gamma == pytest.approx(0.99 ** (1 / K), rel=1e-12)
    for leaf in ("sigma", "b", "bound_penalty", "actor_lr", "critic_lr", "batch_size"):
        assert scaled.algo[leaf] == cfg.algo[leaf], leaf
    assert cfg.algo.alpha == 0.5  # the given config is left as it was
    plan = plan_run(cfg)
    assert float(plan.hyper.alpha) == pytest.approx(0.5 ** (1 / K), rel=1e-6) and plan.algo.n == 2 * K


def test_each_option_off_leaves_its_setting():
    scaled = scaled_config(compose_config(*ACERAC, f"env.time_scale={K}", "keep_in_seconds.schedule=false"))
    assert scaled.algo.alpha == 0.5 and scaled.algo.n == 2 * K
    scaled = scaled_config(compose_config(*ACERAC, f"env.time_scale={K}", "keep_in_seconds.horizon=false"))
    assert scaled.algo.alpha == pytest.approx(0.5 ** (1 / K)) and scaled.algo.n == 2


def test_the_authors_ten_times_finer_settings():
    scaled = scaled_config(compose_config("experiment=paper_hopper", "algo=acerac", "env.time_scale=10"))
    assert scaled.algo.n == 20 and scaled.algo.alpha == pytest.approx(0.933, abs=5e-4)  # their TS10 runs
    assert scaled.algo.learning_starts == 100_000 and scaled.algo.buffer_size == 10_000_000
    assert scaled.algo.updates_per_step == pytest.approx(0.1)


def test_a_negative_alpha_at_finer_control_is_still_named():
    with pytest.raises(ConfigError, match=r"^algo\.alpha=-0\.5 must be >= 0"):
        plan_run(compose_config(*ACERAC, f"env.time_scale={K}", "algo.alpha=-0.5"))


# ---- the window sampler, by hand ------------------------------------------------------------------------------


def _buffer(terminated, truncated, cursor, size, num_envs=1):
    """A buffer of len(terminated) rows whose obs and action are the row's index (env e adds 100 e)."""
    capacity = len(terminated)
    rows = jnp.arange(capacity, dtype=jnp.float32)[:, None] + 100.0 * jnp.arange(num_envs)[None, :]
    column = lambda flags: jnp.tile(jnp.asarray(flags, bool)[:, None], (1, num_envs))  # noqa: E731
    data = replay.Transition(obs=rows[..., None], action=rows[..., None], reward=rows, terminated=column(terminated),
                             truncated=column(truncated), next_obs=rows[..., None] + 0.5,
                             new=jnp.ones((capacity, num_envs), bool), forced=jnp.zeros((capacity, num_envs), bool),
                             log_prob=jnp.zeros((capacity, num_envs)), p=jnp.ones((capacity, num_envs)))
    return replay.ReplayState(data=data, cursor=jnp.int32(cursor), size=jnp.int32(size))


#            rows: 0  1  2  3  4  5  6  7
TERMINATED = [0, 0, 0, 1, 0, 0, 0, 0]  # row 3 ends its episode in a terminal state
TRUNCATED = [0, 0, 0, 0, 0, 1, 0, 0]  # row 5 at a time limit


def _windows(buffer, starts, n=3):
    starts = jnp.asarray(starts, jnp.int32)
    return replay.gather_windows(buffer, starts, jnp.zeros_like(starts), n)


def test_windows_by_hand():
    buffer = _buffer(TERMINATED, TRUNCATED, cursor=0, size=8)  # full, oldest row 0
    windows = _windows(buffer, [0, 1, 3, 4, 6])
    # start 0: the oldest row has no stored previous step; start 1: p = 1, cut at the terminal row 3 (L = 3);
    # start 3: p = 1 (row 2 did not end), L = 1 (row 3 terminates); start 4: row 3 ended, p = 0, cut at the time
    # limit of row 5 (L = 2); start 6: row 5 ended at a time limit, p = 0 as after a terminal; rows 6, 7, 0 (the
    # ring wraps past the newest row only in this hand-made call: sample_windows never draws it), L = 3.
    np.testing.assert_array_equal(windows.p, [False, True, True, False, False])
    np.testing.assert_array_equal(windows.length, [3, 3, 1, 2, 3])
    np.testing.assert_array_equal(windows.data.obs[:, :, 0], [[0, 1, 2], [1, 2, 3], [3, 4, 5], [4, 5, 6], [6, 7, 0]])
    np.testing.assert_array_equal(windows.previous.action[:, 0], [7, 0, 2, 3, 5])
    terminal = acerac.ac.last_valid(windows.data.terminated, windows.length)
    np.testing.assert_array_equal(terminal, [False, True, True, False, False])
    bootstrap_obs = acerac.ac.last_valid(windows.data.next_obs, windows.length)[:, 0]
    np.testing.assert_array_equal(bootstrap_obs, [2.5, 3.5, 3.5, 5.5, 0.5])


def test_the_oldest_row_of_a_wrapped_or_partly_filled_buffer_has_no_previous_step():
    wrapped = _buffer([0] * 8, [0] * 8, cursor=3, size=8)  # oldest row 3; row 2 is the newest
    np.testing.assert_array_equal(_windows(wrapped, [3, 4, 0]).p, [False, True, True])
    partial = _buffer([0] * 8, [0] * 8, cursor=5, size=5)  # rows 0-4 stored
    np.testing.assert_array_equal(_windows(partial, [0, 1, 2]).p, [False, True, True])


def test_sample_windows_draws_only_stored_windows_and_window_rows_reads_beside_them():
    buffer = _buffer(TERMINATED, TRUNCATED, cursor=6, size=6, num_envs=2)  # rows 0-5 stored
    windows = replay.sample_windows(buffer, jax.random.PRNGKey(0), 512, 3)
    assert set(np.asarray(windows.row).tolist()) == {0, 1, 2, 3}  # a window of 3 never passes the newest row 5
    assert set(np.asarray(windows.env).tolist()) == {0, 1}
    np.testing.assert_array_equal(windows.data.obs[:, 0, 0], windows.row + 100 * windows.env)
    side = buffer.data.reward * 10.0  # [capacity, num_envs], written at the buffer's rows
    rows, previous = replay.window_rows(side, windows.row, windows.env, 3)
    np.testing.assert_array_equal(rows, 10.0 * windows.data.reward)
    np.testing.assert_array_equal(previous, 10.0 * windows.previous.reward)


# ---- a real collection ----------------------------------------------------------------------------------------

ALPHA = 0.8


@pytest.fixture(scope="module")
def collected():
    """An agent, and its state after 400 vector steps of 16 inverted pendulums (no update: learning_starts is past
    the budget), alpha = 0.8."""
    agent, plan = _agent(*ACERAC, "num_envs=16", f"algo.alpha={ALPHA}", "algo.learning_starts=100000",
                         "algo.buffer_size=6400")
    state = agent.init(jax.random.PRNGKey(3), plan.hyper)
    collect = jax.jit(lambda s: jax.lax.scan(lambda s, _: agent.collect_step(s), s, None, length=400)[0])
    return agent, collect(state)


def test_the_stored_noise_is_ar1_and_restarts_at_every_episode_start(collected):
    _, state = collected
    xi = np.asarray(state.noise_rows[:, :, 0], np.float64)  # [400, 16]
    data = state.replay.data
    ended = np.asarray(data.terminated | data.truncated)[:-1]  # row i ended its episode: row i+1 starts one
    now, after = xi[:-1], xi[1:]
    # Pairs of consecutive steps of one episode, and pairs of an episode's last step and the next one's first.
    (x, y), (last, first) = (now[~ended], after[~ended]), (now[ended], after[ended])
    assert x.size > 3000 and last.size > 100  # random-policy episodes last ~10-20 steps
    # The lag-1 regression coefficient: E[xi_{t+1} | xi_t and the past] = alpha xi_t also among the steps that did
    # not end their episode (falls depend on the noise, so these steps' xi_t are not N(0, sigma^2), and their
    # Pearson correlation is biased low: 0.77 here); its standard error is sqrt(1 - alpha^2) sigma / |x|,
    # sqrt((1 - alpha^2) / N) where the xi_t have variance sigma^2.
    sigma = 0.4
    slope = (x @ y) / (x @ x)
    assert abs(slope - ALPHA) < 4 * math.sqrt(1 - ALPHA**2) * sigma / math.sqrt(x @ x), slope
    # At an episode start the noise is drawn afresh: sigma eps, independent of the last step of the episode before.
    assert abs((last @ first) / (last @ last)) < 4 * sigma / math.sqrt(last @ last)
    assert np.std(first) == pytest.approx(sigma, rel=4 / math.sqrt(2 * first.size))


def test_the_stored_noise_rebuilds_the_collecting_actor_mean(collected):
    agent, state = collected
    data = state.replay.data
    mean = agent.mean_action(state.actor_params, data.obs)  # the actor has not changed since collection
    np.testing.assert_allclose(data.action - state.noise_rows, mean, atol=1e-5)
    assert bool(jnp.all(data.p == 1.0)) and bool(jnp.all(data.new))  # ACERAC never sustains an action


def test_the_weight_is_one_at_the_collecting_actor(collected):
    agent, state = collected
    with_rows = state.replay._replace(data=(state.replay.data, state.noise_rows))
    batch = agent.sample_minibatch(with_rows, jax.random.PRNGKey(0), 256)
    assert 0 < float(jnp.mean(batch.windows.p)) < 1 and float(jnp.min(batch.windows.length)) == 1
    actor_grads, critic_grads, metrics = agent.gradients(state, batch)
    b = float(state.hyper.b)
    assert float(metrics["mean_weight"]) == pytest.approx(b * math.tanh(1 / b), rel=1e-4)  # rho = 1, every window
    assert float(metrics["truncated_fraction"]) == 0.0
    for grads in (actor_grads, critic_grads):
        leaves = jax.tree.leaves(grads)
        assert all(bool(jnp.all(jnp.isfinite(g))) for g in leaves) and any(float(jnp.abs(g).max()) > 0 for g in leaves)


# ---- tiny runs ------------------------------------------------------------------------------------------------

# The golden cases' configs (tests/test_golden.py), so that the compiled programs are shared.
PYBULLET = [*TINY, "env=hopper", "~tuned@algo", "env.backend=pybullet", "num_envs=2", "env.episode_length=60",
            "eval.episodes=1", "total_timesteps=800"]


@pytest.mark.parametrize("overrides", [ACERAC, [*PYBULLET, "algo=acerac"]], ids=["brax", "pybullet"])
def test_a_tiny_run_learns_with_finite_numbers(tmp_path, overrides):
    train(compose_config(*overrides, "checkpoint.every=0"), tmp_path, log=QUIET)
    with open(tmp_path / "metrics.csv") as f:
        metrics = list(csv.DictReader(f))
    with open(tmp_path / "evaluations.csv") as f:
        evaluations = list(csv.DictReader(f))
    assert len(evaluations) >= 3 and all(math.isfinite(float(r["return_mean"])) for r in evaluations)
    learned = [r for r in metrics if float(r["mean_length"]) > 0]  # chunks with updates
    assert learned
    for row in learned:
        for column in ("actor_loss", "critic_loss", "mean_weight", "mean_value"):
            assert math.isfinite(float(row[column])), (column, row)
        assert 1 <= float(row["mean_length"]) <= 2 and 0 < float(row["previous_fraction"]) <= 1


# ---- learning (slow) ------------------------------------------------------------------------------------------

# Inverted pendulum (Brax generalized, 1000-step episodes: return = steps balanced). The untrained mean-action policy
# falls after ~10 steps and a random policy after ~5-100. With these settings seed 0 balances for the whole episode
# (1000) at every evaluation from 15k steps to 50k, 8 of 10 (~2.5 min on 2 busy cores). With the critic's step 3e-4
# learning oscillated (seed 0 balanced once, at 20k), hence 1e-3. The check, at least 4 evaluations >= 900, fails for
# a broken update: the same run with the actor's score term of the wrong sign never passed 4, with the critic's loss
# of the wrong sign never 20.
LEARNING = [
    "env=inverted_pendulum",
    "env.backend=generalized",
    "num_envs=8",
    "total_timesteps=50000",
    "eval.interval=5000",
    "seed=0",
    "algo=acerac",
    "algo.learning_starts=1000",
    "algo.updates_per_step=0.125",
    "algo.hidden_sizes=[64,64]",
    "algo.batch_size=64",
    "algo.actor_lr=1e-4",
    "algo.critic_lr=1e-3",
    "logger.progress=false",
]


@pytest.mark.slow
def test_learns_inverted_pendulum(tmp_path):
    train(compose_config(*LEARNING), tmp_path, log=QUIET)
    with open(tmp_path / "evaluations.csv") as f:
        returns = [float(row["return_mean"]) for row in csv.DictReader(f)]
    assert returns[0] < 200, returns  # the untrained policy falls quickly
    assert sum(r >= 900 for r in returns) >= 4, returns
