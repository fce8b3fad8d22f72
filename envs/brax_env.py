"""Brax adapter: one bare Brax env turned into a batched, auto-resetting `VecEnv`.

Brax's own EpisodeWrapper/AutoResetWrapper are deliberately not used: AutoResetWrapper overwrites the
observation of a finished episode with the reset one, and the training loop needs that final observation
to bootstrap truncated episodes. Episode counting and resets are done here instead.
"""

from __future__ import annotations

import contextlib
import functools
import io
import warnings
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from envs import sharding
from envs.core import BRAX_BACKENDS, EnvState, StepResult, VecEnv
from envs.host_env import finer_physics


@functools.cache
def load_brax_env(name: str, backend: str, time_scale: int = 1) -> Any:
    """The bare `brax.envs.Env` for (name, backend), built once per process.

    Building parses the MJCF and converts the model to JAX arrays (about 1 s on CPU, mostly tiny
    compiles of array copies); caching also lets every VecEnv of one env share the same `sys` constants.
    time_scale: k > 1 makes the control step k times shorter: the env's pipeline steps per control step
    (`n_frames`) and the integrator step (`sys.opt.timestep`) become `host_env.finer_physics`'s. Brax's rewards
    read `env.dt`, which follows.
    """
    if backend not in BRAX_BACKENDS:
        raise ValueError(f"env.backend={backend!r} is not one of: {', '.join(BRAX_BACKENDS)}")
    brax_envs = import_brax()
    with warnings.catch_warnings():
        # Brax warns, on every model it loads, that its own pipelines are no longer maintained and points to MJX.
        # The project offers both on purpose (env.backend: the Brax pipelines are the fast ones on a CPU, mjx the
        # maintained one), so the warning says nothing to its users; only that message is silenced.
        warnings.filterwarnings("ignore", message="Brax System, piplines and environments are not actively",
                                category=UserWarning)
        env = brax_envs.get_environment(name, backend=backend)
    if time_scale > 1:
        # PipelineEnv keeps its pipeline steps per env step in `_n_frames` (no public setter; every Brax env
        # takes `n_frames` from its backend-specific defaults, so it is set after building rather than passed).
        frames, timestep = finer_physics(int(env._n_frames), float(env.sys.opt.timestep), time_scale)
        env._n_frames = frames
        env.sys = env.sys.tree_replace({"opt.timestep": timestep})
    return env


@functools.cache
def import_brax() -> Any:
    """``brax.envs``, imported (deferred: importing brax costs ~2 s and host backends never need it).

    Brax imports MuJoCo's MJX, which prints "Failed to import warp" and "Failed to import mujoco_warp" on stdout
    when NVIDIA Warp (an optional MJX backend for NVIDIA GPUs) is not installed. The project runs MJX through XLA
    and never uses Warp, so on every machine without it those lines look like an error and are not one: exactly
    those lines are dropped; anything else the import prints is passed on.
    """
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        import brax.envs
    for line in printed.getvalue().splitlines():
        if not line.startswith(("Failed to import warp:", "Failed to import mujoco_warp:")):
            print(line)
    return brax.envs


@functools.cache
def jitted_physics(name: str, backend: str, time_scale: int = 1) -> tuple[Any, Any]:
    """(reset, step) of the bare Brax env (name, backend), each wrapped in `jax.jit` once per process.

    Tracing Brax's physics in Python is most of what it costs to build a training program (inverted_pendulum,
    generalized: about a second per trace of `reset` on a CPU, and a program traces it several times: the
    shape probe, the initial reset, the reset pool, the evaluator). JAX caches the trace of a jitted function
    by its abstract arguments, so every VecEnv and every program of one process that steps this env (any
    num_envs: vmap batches the cached trace) traces the physics once. Inside an outer jit the inner call is
    inlined by XLA, so the compiled program is the same.
    """
    brax_env = load_brax_env(name, backend, time_scale)
    return jax.jit(brax_env.reset), jax.jit(brax_env.step)


def _split_per_env(keys: jax.Array) -> tuple[jax.Array, jax.Array]:
    """[num_envs] keys -> ([num_envs] keys to carry, [num_envs] keys to use now)."""
    pairs = jax.vmap(jax.random.split)(keys)  # [num_envs, 2] keys
    return pairs[:, 0], pairs[:, 1]


def select_envs(mask: jax.Array, if_true: Any, if_false: Any) -> Any:
    """Per-env choice between two batched pytrees. mask: [num_envs] bool; leaves [num_envs, ...]."""

    def select(a: jax.Array, b: jax.Array) -> jax.Array:
        return jnp.where(mask.reshape(mask.shape + (1,) * (a.ndim - 1)), a, b)

    return jax.tree.map(select, if_true, if_false)


class ResetPool(NamedTuple):
    """One fresh, never used episode start per env slot (leaves [num_envs, ...]) and whether it was taken."""

    physics: Any
    used: jax.Array  # [num_envs] bool


class Restart(NamedTuple):
    """How ended episodes start again inside ``step``; ``next_starts(keys)`` gives each slot's next fresh start
    (physics [n, ...]) from the slots' key chains (``EnvState.key``).

    init(slot_keys [n], next_starts) -> what ``EnvState.reset_pool`` holds at a reset (None if nothing);
    step(ended [n] bool, stepped physics, state, next_starts) -> (physics after the restarts, reset_pool).

    Every strategy must give the same numbers: the j-th episode of slot i starts from the j-th start of that slot's
    own chain, whenever it is computed. Training uses :data:`POOL`; benchmarks/env_layer.py measures others
    against it and tests/test_envs.py checks that they agree.
    """

    init: Any
    step: Any


def _pool_init(slot_keys: jax.Array, next_starts: Any) -> ResetPool:
    return ResetPool(physics=next_starts(slot_keys), used=jnp.zeros(slot_keys.shape[0], bool))


def _pool_step(ended: jax.Array, stepped: Any, state: EnvState, next_starts: Any) -> tuple[Any, ResetPool]:
    # Redraw before an ended env would take a start that another episode already used. Slots whose start is unused
    # draw it again from the same key: the redraw changes no start, it only makes new ones.
    pool = jax.lax.cond(jnp.any(ended & state.reset_pool.used), lambda p: _pool_init(state.key, next_starts),
                        lambda p: p, state.reset_pool)
    return select_envs(ended, pool.physics, stepped), pool._replace(used=pool.used | ended)


# An ended env takes its slot's precomputed fresh start from EnvState.reset_pool, a select; the whole pool is
# redrawn (one batched reset, under a batch-level lax.cond) only when a slot ends whose start was already taken.
# The reset then runs about once per episode length instead of at every step where some env ended (over a PPO
# hopper run the pool is redrawn at a small fraction of the vector steps; measured: docs/benchmarks.md).
POOL = Restart(init=_pool_init, step=_pool_step)


def make_vec_env(name: str, backend: str, num_envs: int, episode_length: int, spread: bool = False,
                 time_scale: int = 1, restart: Restart = POOL) -> VecEnv:
    """Batched Brax env. Inputs are assumed validated by `envs.make`; episode_length counts env steps.

    time_scale: k > 1 steps the physics of a k times shorter control step (`load_brax_env`) and divides each
    step's reward by k (envs.make says why).

    spread: split the physics state over this process's CPU devices when there are several and they divide
    num_envs (`envs/sharding.py`); observations, rewards and flags come back whole on every device. A split env's
    `share` is the same env for one device's num_envs / devices environments, for code that steps each device's
    environments on that device alone (`sharding.per_device`).

    restart: how ended episodes start again inside `step` (`Restart`; training's is `POOL`). Every episode starts
    from its own fresh random draw: the j-th episode of slot i from `reset` of the j-th key of that slot's own
    chain (`EnvState.key`, advanced only when the slot's episode ends). A start does not depend on when it was
    computed, so a split env whose devices redraw their own shares of the pool apart (`share`, stepped by
    `sharding.per_device`) steps every env as one whole env does.
    """
    brax_env = load_brax_env(name, backend, time_scale)
    physics_reset, physics_step = jitted_physics(name, backend, time_scale)

    # Brax's `env.observation_size` runs `reset` op by op, compiling each of its hundreds of tiny ops
    # separately: tens of seconds on a CPU, where tracing it costs about one (measured: docs/benchmarks.md).
    physics_spec = jax.eval_shape(physics_reset, jax.random.PRNGKey(0))
    obs_size = physics_spec.obs.shape[-1]
    info_names = tuple(sorted(physics_spec.metrics))  # Brax's per-step metrics: reward parts, positions, velocities
    action_size = brax_env.action_size
    dt = float(brax_env.dt)
    # Brax envs take actions in [-1, 1] and scale them to the actuator ranges themselves.
    action_low, action_high = -1.0, 1.0

    layout = sharding.env_layout(num_envs) if spread else None
    split_sharding, whole_sharding = (layout.split, layout.whole) if layout else (None, None)

    def laid_out(state: EnvState) -> EnvState:
        # The physics, its pool of fresh starts and the per-env keys stay split; what agents read is whole.
        return EnvState(
            physics=sharding.constrain(state.physics, split_sharding),
            obs=sharding.constrain(state.obs, whole_sharding),
            episode_step=sharding.constrain(state.episode_step, whole_sharding),
            key=sharding.constrain(state.key, split_sharding),
            reset_pool=sharding.constrain(state.reset_pool, split_sharding),
        )

    batched_reset = jax.vmap(physics_reset)  # keys [num_envs] -> physics [num_envs, ...]
    batched_step = jax.vmap(physics_step)  # physics [num_envs, ...], action [num_envs, act] -> physics

    def pin_dtypes(physics: Any) -> Any:
        # Some envs return Python floats after a step (inverted_pendulum: reward=1.0), which vmap turns
        # into weak-typed arrays; pinning every leaf to its reset dtype keeps scan carries and both
        # `cond` branches the same type.
        return jax.tree.map(lambda x, spec: x.astype(spec.dtype), physics, physics_spec)

    def next_starts(keys: jax.Array) -> Any:
        """[n] slot keys (`EnvState.key`) -> each slot's next fresh start, physics [n, ...]."""
        return pin_dtypes(batched_reset(_split_per_env(keys)[1]))

    def reset(key: jax.Array) -> EnvState:
        """key: one PRNG key -> EnvState with num_envs independently randomised episodes."""
        first_keys = jax.random.split(key, num_envs)
        physics = next_starts(first_keys)
        slot_keys = _split_per_env(first_keys)[0]  # each slot's chain, for its later episodes
        return laid_out(EnvState(
            physics=physics,
            obs=physics.obs.astype(jnp.float32),
            episode_step=jnp.zeros(num_envs, jnp.int32),
            key=slot_keys,
            reset_pool=restart.init(slot_keys, next_starts),
        ))

    def step(state: EnvState, action: jax.Array) -> tuple[EnvState, StepResult]:
        """action: [num_envs, action_size], any real values (clipped here, as PyBullet does)."""
        if action.shape != (num_envs, action_size):
            raise ValueError(f"action.shape={action.shape} must be {(num_envs, action_size)} for {name}")
        action = jnp.clip(action, action_low, action_high)
        stepped = pin_dtypes(batched_step(sharding.constrain(state.physics, split_sharding), action))

        terminated = stepped.done > 0.5  # brax's done is a float 0/1
        episode_step = state.episode_step + 1
        truncated = (episode_step >= episode_length) & ~terminated
        ended = terminated | truncated

        # An ended slot starts from its chain's next start and then advances its chain, whatever the strategy.
        physics, pool = restart.step(ended, stepped, state, next_starts)
        keys = select_envs(ended, _split_per_env(state.key)[0], state.key)

        next_obs = physics.obs.astype(jnp.float32)
        next_state = laid_out(EnvState(
            physics=physics,
            obs=next_obs,
            episode_step=jnp.where(ended, 0, episode_step).astype(jnp.int32),
            key=keys,
            reset_pool=pool,
        ))
        reward = stepped.reward.astype(jnp.float32)
        result = StepResult(
            obs=next_state.obs,
            reward=reward / time_scale if time_scale > 1 else reward,
            terminated=terminated,
            truncated=truncated,
            final_obs=stepped.obs.astype(jnp.float32),
            info={k: stepped.metrics[k].astype(jnp.float32) for k in info_names},
        )
        return next_state, sharding.constrain(result, whole_sharding)

    return VecEnv(
        name=name,
        backend=backend,
        num_envs=num_envs,
        obs_size=obs_size,
        action_size=action_size,
        episode_length=episode_length,
        dt=dt,
        reset=reset,
        step=step,
        info_names=info_names,
        action_low=action_low,
        action_high=action_high,
        layout=layout,
        # One device's environments, stepped inside sharding.per_device: the same env, not split.
        share=make_vec_env(name, backend, num_envs // layout.devices, episode_length, time_scale=time_scale,
                           restart=restart) if layout else None,
        time_scale=time_scale,
    )
