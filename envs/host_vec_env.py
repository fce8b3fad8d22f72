"""The JAX side of the host backends: a `VecEnv` over a `HostVecEnv` (envs/host_env.py), its reset and step
behind `jax.experimental.io_callback`, and the builders `make_host_vec_env` / `make_gym_vec_env`.

    venv = make_host_vec_env("hopper", "pybullet", num_envs=8)
    state = jax.jit(venv.reset)(jax.random.PRNGKey(0))
    state, result = jax.jit(venv.step)(state, action)     # also inside lax.scan: one callback per vector step
    host_env_of(venv).close()                              # or host_env.close_all(); atexit does it too

See envs/host_env.py for seeding, episodes, actions and processes.
"""

from __future__ import annotations

import numbers
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import io_callback

from envs.core import EnvState, StepResult, VecEnv
from envs.host_env import (
    _BACKEND_IDS,
    DEFAULT_TIMEOUT_S,
    HOST_BACKENDS,
    HostVecEnv,
    _import_gymnasium,
    default_workers,
    positive_int,
    unsplittable,
)


def host_env_of(venv: VecEnv) -> HostVecEnv:
    """The HostVecEnv behind a VecEnv made here (for close(), worker_pids, ...)."""
    host = venv.host
    if not isinstance(host, HostVecEnv):
        raise ValueError(f"env.backend={venv.backend!r} is not a host env; host_env_of needs a VecEnv made here")
    return host


def make_host_vec_env(name: str, backend: str, num_envs: int, episode_length: int = 1000, **kwargs: Any) -> VecEnv:
    """`num_envs` auto-resetting copies of env `name` (e.g. "hopper") simulated on the host by `backend`.

    backend: "pybullet" (PYBULLET_IDS, registered by `import pybullet_envs_gymnasium`) or "mujoco"
    (Gymnasium's MuJoCo v5 envs, MUJOCO_IDS). kwargs go to make_gym_vec_env. Raises ValueError (one line
    naming the field) on bad input, before starting anything.
    """
    if backend not in HOST_BACKENDS:
        raise ValueError(f"env.backend={backend!r} is not one of: {', '.join(HOST_BACKENDS)}")
    ids = _BACKEND_IDS[backend]
    if name not in ids:
        raise ValueError(f"env.name={name!r} is not one of: {', '.join(ids)} (backend {backend})")
    return make_gym_vec_env(ids[name], num_envs, episode_length, name=name, backend=backend, **kwargs)


def _check_env_id(env_id: object) -> str | None:
    """Raises ValueError unless ``env_id`` is a registered Gymnasium id whose simulator imports; returns that
    simulator ("pybullet", "mujoco") or None for any other env."""
    if not isinstance(env_id, str):
        raise ValueError(f"env.env_id={env_id!r} must be a registered Gymnasium id (a str)")
    try:
        gym = _import_gymnasium()
    except ImportError as error:
        raise ValueError(f"env.env_id={env_id!r} needs gymnasium, which does not import: {error}") from None
    try:
        spec = gym.spec(env_id)
    except Exception as error:
        first_line = (str(error).splitlines() or [""])[0]
        raise ValueError(f"env.env_id={env_id!r} is not a registered Gymnasium id: {first_line}") from None
    if "mujoco" in str(spec.entry_point):
        try:
            import gymnasium.envs.mujoco  # noqa: F401
            import mujoco  # noqa: F401
        except ImportError as error:
            raise ValueError(f"env.env_id={env_id!r} needs gymnasium[mujoco], which does not import: {error}") from None
        return "mujoco"
    return "pybullet" if "pybullet" in str(spec.entry_point) else None


def make_gym_vec_env(
    env_id: str,
    num_envs: int,
    episode_length: int = 1000,
    *,
    name: str | None = None,
    backend: str = "gymnasium",
    num_workers: int | None = None,
    share_with_host: bool = False,
    make_kwargs: dict[str, Any] | None = None,
    timeout_s: float = DEFAULT_TIMEOUT_S,
    time_scale: int = 1,
) -> VecEnv:
    """A VecEnv over any registered Gymnasium id with 1-D Box observation and action spaces.

    time_scale: k >= 1 makes a PyBullet or MuJoCo env's control step k times shorter and divides its rewards by k
    (host_env.finer_physics; envs.make says what it keeps). episode_length counts the finer env steps.

    num_workers: None -> default_workers(num_envs); 0 -> every env in this process; k >= 1 -> k worker
    processes (at most num_envs), plus a share in this process if share_with_host.
    make_kwargs: extra gym.make arguments (picklable). timeout_s: longest wait for a worker's reply.
    name/backend: what the VecEnv reports (default: env_id, "gymnasium").
    """
    simulator = _check_env_id(env_id)
    num_envs = positive_int("num_envs", num_envs)
    episode_length = positive_int("episode_length", episode_length)
    time_scale = positive_int("time_scale", time_scale)
    if time_scale > 1 and simulator not in HOST_BACKENDS:
        raise unsplittable(env_id, time_scale)  # before any worker starts
    if num_workers is None:
        num_workers, share_with_host = default_workers(num_envs)
    if isinstance(num_workers, bool) or not isinstance(num_workers, numbers.Integral) or num_workers < 0:
        raise ValueError(f"env.num_workers={num_workers!r} must be None or an integer >= 0")
    host = HostVecEnv(env_id, num_envs, episode_length, int(num_workers), share_with_host, make_kwargs, timeout_s,
                      time_scale)
    return _vec_env(host, name or env_id, backend)


def _vec_env(host: HostVecEnv, name: str, backend: str) -> VecEnv:
    n, d, a = host.num_envs, host.obs_size, host.action_size
    low = np.asarray(host.action_low, np.float32)
    high = np.asarray(host.action_high, np.float32)
    physics_struct = jax.ShapeDtypeStruct((n, 2), jnp.int32)
    obs_struct = jax.ShapeDtypeStruct((n, d), jnp.float32)
    info_names = host.info_names
    packed_struct = jax.ShapeDtypeStruct((n, host.row_size), jnp.float32)

    def reset(key: jax.Array) -> EnvState:
        """key: one PRNG key -> EnvState; resets sub-env i with seed s + i, s a uint32 drawn from key."""
        seed_key, carry_key = jax.random.split(key)
        seed = jax.random.bits(seed_key, (), jnp.uint32)
        physics, obs = io_callback(host.host_reset, (physics_struct, obs_struct), seed, ordered=True)
        return EnvState(
            physics=physics,
            obs=obs,
            episode_step=jnp.zeros(n, jnp.int32),
            key=jax.random.split(carry_key, n),
        )

    def step(state: EnvState, action: jax.Array) -> tuple[EnvState, StepResult]:
        """action: [num_envs, action_size], any real values, passed to the simulator as they are (module doc)."""
        if action.shape != (n, a):
            raise ValueError(f"action.shape={action.shape} must be {(n, a)} for {name}")
        # A non-finite action only comes from a diverged policy. The simulators assert on it (PyBullet) or carry
        # it into their state (MuJoCo), so it is sent as 0: the chunk then ends and the training loop's finite
        # check stops the run with the step and the quantity, its last good checkpoint kept.
        action = action.astype(jnp.float32)
        action = jnp.where(jnp.isfinite(action), action, 0.0)
        payload = jnp.concatenate([state.physics, jax.lax.bitcast_convert_type(action, jnp.int32)], axis=1)
        physics, packed = io_callback(host.host_step, (physics_struct, packed_struct), payload, ordered=True)
        obs = packed[:, :d]
        terminated = packed[:, 2 * d + 1] > 0.5
        truncated = packed[:, 2 * d + 2] > 0.5
        next_state = EnvState(
            physics=physics,
            obs=obs,
            episode_step=jnp.where(terminated | truncated, 0, state.episode_step + 1).astype(jnp.int32),
            key=state.key,
        )
        result = StepResult(
            obs=obs,
            reward=packed[:, 2 * d],
            terminated=terminated,
            truncated=truncated,
            final_obs=packed[:, d : 2 * d],
            info={name: packed[:, 2 * d + 3 + i] for i, name in enumerate(info_names)},
        )
        return next_state, result

    uniform = bool(np.all(low == low[0]) and np.all(high == high[0]))
    return VecEnv(
        name=name,
        backend=backend,
        num_envs=n,
        obs_size=d,
        action_size=a,
        episode_length=host.episode_length,
        dt=host.dt,
        time_scale=host.time_scale,
        reset=reset,
        step=step,
        host=host,
        info_names=info_names,
        # Scalar bounds of the action space for the VecEnv (the envs' own; nothing is clipped here).
        action_low=float(low[0]) if uniform else float(low.min()),
        action_high=float(high[0]) if uniform else float(high.max()),
    )
