"""Tests of the env layer (envs/): input checks, shapes, auto-reset semantics, action clipping.

Compiling a Brax step on CPU takes seconds (hopper ~20 s), so each env config is compiled once in a
module fixture and the tests share it. Actions are built as float32 (not weakly typed Python floats), so
they hit the same compiled step.
"""

from __future__ import annotations

import sys
from pathlib import Path

import brax.envs
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs import brax_env

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import env_layer  # noqa: E402  (benchmarks/: the reset strategies it measures against training's)

PENDULUM_ENVS = 2
HOPPER_ENVS = 3
HOPPER_EPISODE = 5


def jit_step_and_raw(venv: envs.VecEnv):
    """One compile giving both the wrapped step and brax's raw step of the same physics and action."""
    raw_step = jax.vmap(brax_env.jitted_physics(venv.name, venv.backend, venv.time_scale)[1])

    def step_and_raw(state, action):
        next_state, result = venv.step(state, action)
        return next_state, result, raw_step(state.physics, action)

    return jax.jit(step_and_raw)


@pytest.fixture(scope="module")
def pendulum():
    venv = envs.make("inverted_pendulum", "generalized", num_envs=PENDULUM_ENVS, episode_length=1000)
    return venv, jax.jit(venv.reset), jax.jit(venv.step)


@pytest.fixture(scope="module")
def hopper():
    venv = envs.make("hopper", "generalized", num_envs=HOPPER_ENVS, episode_length=HOPPER_EPISODE)
    return venv, jax.jit(venv.reset), jit_step_and_raw(venv)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"name": "foo"}, "name"),
        ({"name": "hopper", "backend": "bullet"}, "backend"),
        ({"name": "hopper", "num_envs": 0}, "num_envs"),
        ({"name": "hopper", "num_envs": 2.0}, "num_envs"),
        ({"name": "hopper", "num_envs": True}, "num_envs"),
        ({"name": "hopper", "episode_length": 0}, "episode_length"),
    ],
)
def test_make_rejects_bad_input_with_one_line(kwargs, field):
    loads_before = brax_env.load_brax_env.cache_info()
    with pytest.raises(ValueError) as error:
        envs.make(**kwargs)
    message = str(error.value)
    assert "\n" not in message
    assert message.startswith(f"env.{field}=")
    if field in ("name", "backend"):
        allowed = envs.ENV_NAMES if field == "name" else envs.BACKENDS
        assert message.endswith(", ".join(allowed))
    assert brax_env.load_brax_env.cache_info() == loads_before  # rejected before building anything


def test_make_defaults_and_caching():
    assert set(envs.DEFAULT_BACKEND) == set(envs.ENV_NAMES)
    assert set(envs.DEFAULT_BACKEND.values()) <= set(envs.BACKENDS)
    venv = envs.make("inverted_pendulum", "generalized", num_envs=PENDULUM_ENVS, episode_length=1000)
    # Same arguments, same object: jit caches keyed on venv.step stay warm.
    assert envs.make("inverted_pendulum", "generalized", PENDULUM_ENVS, 1000) is venv
    # The bare env: no brax EpisodeWrapper/AutoResetWrapper (they would overwrite the final obs).
    bare = brax_env.load_brax_env("inverted_pendulum", "generalized")
    assert isinstance(bare, brax.envs.PipelineEnv) and not isinstance(bare, brax.envs.Wrapper)


@pytest.mark.parametrize("env_fixture", ["pendulum", "hopper"])
def test_reset_and_step_shapes_and_dtypes(env_fixture, request):
    venv, reset, step = request.getfixturevalue(env_fixture)
    n, obs_size = venv.num_envs, venv.obs_size
    assert (venv.obs_size, venv.action_size) == {"pendulum": (4, 1), "hopper": (11, 3)}[env_fixture]
    assert venv.dt > 0 and (venv.action_low, venv.action_high) == (-1.0, 1.0)

    state = reset(jax.random.PRNGKey(0))
    assert state.obs.shape == (n, obs_size) and state.obs.dtype == jnp.float32
    assert state.episode_step.shape == (n,) and state.episode_step.dtype == jnp.int32
    assert jax.tree.leaves(state.physics)[0].shape[0] == n
    assert not np.allclose(state.obs[0], state.obs[1])  # envs are randomised independently

    state, result, *_ = step(state, jnp.zeros((n, venv.action_size)))
    for field in ("obs", "final_obs"):
        assert getattr(result, field).shape == (n, obs_size)
        assert getattr(result, field).dtype == jnp.float32
    assert result.reward.shape == (n,) and result.reward.dtype == jnp.float32
    for field in ("terminated", "truncated"):
        assert getattr(result, field).shape == (n,) and getattr(result, field).dtype == jnp.bool_
    assert state.obs.dtype == jnp.float32 and state.episode_step.dtype == jnp.int32
    np.testing.assert_array_equal(state.episode_step, np.ones(n))
    np.testing.assert_array_equal(result.obs, state.obs)


def test_truncation_keeps_final_obs(hopper):
    venv, reset, step_and_raw = hopper
    state = reset(jax.random.PRNGKey(1))
    actions = jax.random.uniform(
        jax.random.PRNGKey(2), (HOPPER_EPISODE, venv.num_envs, venv.action_size), minval=-0.3, maxval=0.3
    )
    for t in range(HOPPER_EPISODE):
        state, result, raw_physics = step_and_raw(state, actions[t])
        # Every step reports what brax's own step reached, whether or not it then reset.
        np.testing.assert_allclose(result.final_obs, raw_physics.obs, rtol=1e-6, atol=1e-6)
        assert not result.terminated.any(), "hopper should not fall in 5 small steps"
        if t < HOPPER_EPISODE - 1:
            assert not result.truncated.any()
            np.testing.assert_array_equal(result.obs, result.final_obs)
            np.testing.assert_array_equal(state.episode_step, np.full(venv.num_envs, t + 1))

    assert result.truncated.all()
    np.testing.assert_array_equal(state.episode_step, np.zeros(venv.num_envs))
    np.testing.assert_array_equal(state.obs, result.obs)
    assert np.all(np.abs(result.obs - result.final_obs).max(axis=1) > 1e-3)
    np.testing.assert_array_equal(state.physics.done, np.zeros(venv.num_envs))  # a fresh episode


def run_until_terminated(step, state, action, max_steps=200):
    """Steps with a constant action until any env terminates; returns (state, result, steps taken)."""
    for t in range(1, max_steps + 1):
        state, result = step(state, action)
        if result.terminated.any():
            return state, result, t
    raise AssertionError(f"no env terminated within {max_steps} steps")


def test_termination_resets_with_fresh_randomness(pendulum):
    venv, reset, step = pendulum
    state = reset(jax.random.PRNGKey(3))
    max_action = jnp.full((venv.num_envs, venv.action_size), venv.action_high, jnp.float32)
    episode_starts = [np.asarray(state.obs)]
    for _ in range(2):
        state, result, steps = run_until_terminated(step, state, max_action)
        assert steps > 1
        assert result.terminated.all() and not result.truncated.any()  # same push: both fall together
        assert np.all(np.abs(result.final_obs[:, 1]) > 0.2)  # the pole is past brax's 0.2 rad limit
        assert np.all(np.abs(result.obs) < 0.02)  # reset obs: noise of +-0.01 around upright
        np.testing.assert_array_equal(state.episode_step, np.zeros(venv.num_envs))
        episode_starts.append(np.asarray(result.obs))

    # Consecutive episodes in one slot start from different observations (a fresh key per reset).
    for slot in range(venv.num_envs):
        starts = [start[slot] for start in episode_starts]
        for a in range(len(starts)):
            for b in range(a + 1, len(starts)):
                assert not np.allclose(starts[a], starts[b]), (slot, a, b)


def test_actions_are_clipped(pendulum):
    venv, reset, step = pendulum
    state = reset(jax.random.PRNGKey(4))
    shape = (venv.num_envs, venv.action_size)
    for bound in (venv.action_high, venv.action_low):
        clipped, _ = step(state, jnp.full(shape, bound, jnp.float32))
        beyond, _ = step(state, jnp.full(shape, 5.0 * bound, jnp.float32))
        jax.tree.map(np.testing.assert_array_equal, beyond.physics, clipped.physics)
    moved, _ = step(state, jnp.full(shape, 0.5, jnp.float32))
    assert not np.allclose(moved.obs, clipped.obs)  # the action does reach the physics


def test_all_reset_modes_agree(pendulum):
    """Training's auto-reset (brax_env.POOL) and the two strategies benchmarks/env_layer.py measures against it
    (``cond``: the batched reset on steps where some env ended; ``where``: every step) give identical trajectories,
    resets included: the pool's redraws (here every slot's second and third fall redraws it) change no start."""
    venv, _, _ = pendulum
    by_mode = {mode: brax_env.make_vec_env(venv.name, venv.backend, venv.num_envs, venv.episode_length,
                                           restart=restart) for mode, restart in env_layer.RESTARTS.items()}
    steps = {mode: jax.jit(env.step) for mode, env in by_mode.items()}
    states = {mode: jax.jit(env.reset)(jax.random.PRNGKey(5)) for mode, env in by_mode.items()}
    action = jnp.full((venv.num_envs, venv.action_size), 0.8, jnp.float32)
    terminations = 0
    for _ in range(60):  # three falls of the pole under this push
        results = {}
        for mode in by_mode:
            states[mode], results[mode] = steps[mode](states[mode], action)
        for mode in ("pool", "where"):
            jax.tree.map(np.testing.assert_array_equal, (states[mode]._replace(reset_pool=None), results[mode]),
                         (states["cond"], results["cond"]))
        terminations += int(results["cond"].terminated.sum())
    assert terminations >= 3 * venv.num_envs


def test_pool_resets_take_fresh_never_used_starts(pendulum):
    """Pool mode: every episode starts from its own fresh draw, also when a slot ends twice between redraws."""
    venv, reset, step = pendulum
    state = reset(jax.random.PRNGKey(6))
    assert state.reset_pool is not None and not np.any(state.reset_pool.used)
    starts = [np.asarray(state.obs)]
    action = jnp.full((venv.num_envs, venv.action_size), venv.action_high, jnp.float32)
    for _ in range(3):  # three falls in every slot: the second one must redraw the pool first
        state, result, _ = run_until_terminated(step, state, action)
        np.testing.assert_array_equal(state.obs, state.reset_pool.physics.obs)  # took the pool's start
        assert np.all(state.reset_pool.used)
        starts.append(np.asarray(result.obs))
    flat = np.concatenate(starts)  # [4 * num_envs, obs_dim]: no two episodes share a start
    assert len({tuple(row) for row in flat.round(7)}) == len(flat)


def test_enable_compilation_cache(tmp_path, monkeypatch):
    previous = jax.config.jax_compilation_cache_dir
    try:
        monkeypatch.setenv("SUSACER_JAX_CACHE", str(tmp_path / "from_env"))
        assert envs.enable_compilation_cache() == tmp_path / "from_env"
        assert jax.config.jax_compilation_cache_dir == str(tmp_path / "from_env")
        assert envs.enable_compilation_cache(tmp_path / "explicit") == tmp_path / "explicit"
        jax.jit(lambda x: x * 3 + 1)(jnp.arange(3.0)).block_until_ready()
        assert any((tmp_path / "explicit").iterdir())  # the compiled program was written
    finally:
        from jax.experimental.compilation_cache import compilation_cache

        jax.config.update("jax_compilation_cache_dir", previous)
        compilation_cache.reset_cache()


def test_physics_is_traced_once_for_every_vec_env_and_program(monkeypatch):
    """Programs built on any VecEnv of one Brax env (any num_envs) reuse one trace of its physics: tracing Brax in
    Python is most of the time it takes to build a training program."""
    from brax.generalized import pipeline

    traces = []
    original_init = pipeline.init
    monkeypatch.setattr(pipeline, "init", lambda *args, **kwargs: traces.append(1) or original_init(*args, **kwargs))
    bare = brax_env.load_brax_env("inverted_pendulum", "generalized")
    jax.eval_shape(lambda key: bare.reset(key), jax.random.PRNGKey(0))  # a new function: JAX has no trace of it
    assert len(traces) == 1  # the counter sees a trace of the bare physics

    first = brax_env.make_vec_env("inverted_pendulum", "generalized", 5, 100)
    jax.jit(first.reset).lower(jax.random.PRNGKey(0))  # traces the shared jitted physics, unless an earlier test did
    traced = len(traces)
    second = brax_env.make_vec_env("inverted_pendulum", "generalized", 7, 100)
    state = jax.eval_shape(second.reset, jax.random.PRNGKey(0))
    jax.jit(second.step).lower(state, jnp.zeros((7, second.action_size), jnp.float32))  # the pool reset calls init
    assert len(traces) == traced


def test_brax_steps_report_their_reward_parts():
    """StepResult.info holds the env's own parts of each step: Brax hopper's reward is their sum."""
    venv = envs.make("hopper", "spring", 4, 100)
    assert {"reward_forward", "reward_healthy", "reward_ctrl", "x_velocity"} <= set(venv.info_names)
    state = jax.jit(venv.reset)(jax.random.PRNGKey(0))
    actions = jax.random.uniform(jax.random.PRNGKey(1), (20, 4, venv.action_size), minval=-1, maxval=1)
    _, results = jax.jit(lambda s, a: jax.lax.scan(venv.step, s, a))(state, actions)
    info = results.info
    parts = info["reward_forward"] + info["reward_healthy"] + info["reward_ctrl"]
    np.testing.assert_allclose(np.asarray(parts), np.asarray(results.reward), rtol=1e-5, atol=1e-5)
    assert float(jnp.abs(info["x_velocity"]).max()) > 0.0


def test_the_evaluator_averages_the_envs_own_parts_over_each_episode():
    """EvalResult.info: per episode, the mean per step of each info entry up to the episode's end, against a plain
    Python loop over the same steps."""
    from susacer_jax.run.evaluation import make_evaluator

    venv = envs.make("hopper", "spring", 3, 150)
    policy = lambda params, obs: jnp.tanh(obs[:, :venv.action_size] * params - 1.0)  # noqa: E731  (it falls)
    result = jax.jit(make_evaluator(venv, policy))(jnp.float32(3.0), jax.random.PRNGKey(5))

    state = venv.reset(jax.random.PRNGKey(5))
    sums = {k: np.zeros(3) for k in venv.info_names}
    returns, lengths, done = np.zeros(3), np.zeros(3), np.zeros(3, bool)
    for _ in range(venv.episode_length):
        state, step = venv.step(state, policy(jnp.float32(3.0), state.obs))
        for k in sums:
            sums[k] += np.where(done, 0.0, np.asarray(step.info[k]))
        returns += np.where(done, 0.0, np.asarray(step.reward))
        lengths += ~done
        done |= np.asarray(step.terminated | step.truncated)
        if done.all():
            break
    np.testing.assert_allclose(np.asarray(result.returns), returns, rtol=1e-5)
    np.testing.assert_array_equal(np.asarray(result.lengths), lengths)
    for k in sums:
        np.testing.assert_allclose(np.asarray(result.info[k]), sums[k] / lengths, rtol=1e-4, atol=1e-6, err_msg=k)
    assert lengths.min() < venv.episode_length  # an episode ended early: the cut at its end is tested
