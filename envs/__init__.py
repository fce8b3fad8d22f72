"""Environment layer: `make(name, backend, num_envs, episode_length) -> VecEnv`.

Example:
    venv = envs.make("hopper", num_envs=64)
    state = venv.reset(jax.random.PRNGKey(0))
    state, result = jax.jit(venv.step)(state, action)  # action: [64, venv.action_size]
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

from envs import sharding  # noqa: F401  (envs.sharding; imports no JAX at module level)
from envs.core import BACKENDS, BRAX_BACKENDS, ENV_NAMES, HOST_BACKENDS, EnvState, StepResult, VecEnv
from envs.host_env import positive_int  # one check for every backend

__all__ = [
    "BACKENDS",
    "BRAX_BACKENDS",
    "HOST_BACKENDS",
    "DEFAULT_BACKEND",
    "ENV_NAMES",
    "EnvState",
    "StepResult",
    "VecEnv",
    "enable_compilation_cache",
    "make",
]

# Backend used when `make(..., backend=None)`: the fastest in env steps/s at num_envs=64 on a 2-core CPU
# (docs/benchmarks.md, "env layer": Brax's spring pipeline is the fastest for every env but the double pendulum,
# where MJX is). Spring is the cheapest and least accurate Brax physics (joints as stiff springs, impulse
# contacts); pass backend="generalized" or "mjx" explicitly where physical fidelity matters more than speed, and
# re-measure on a GPU, where the ranking differs.
DEFAULT_BACKEND: dict[str, str] = {
    "ant": "spring",
    "halfcheetah": "spring",
    "hopper": "spring",
    "walker2d": "spring",
    "inverted_pendulum": "spring",
    "inverted_double_pendulum": "mjx",
}

DEFAULT_CACHE_DIR = Path("~/.cache/susacer_jax/jax")


def _check_choice(field: str, value: object, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"env.{field}={value!r} is not one of: {', '.join(allowed)}")


def make(name: str, backend: str | None = None, num_envs: int = 1, episode_length: int = 1000,
         spread: bool = False, time_scale: int = 1) -> VecEnv:
    """`num_envs` auto-resetting copies of env `name` on `backend` (None: DEFAULT_BACKEND[name]).

    time_scale: k >= 1 gives the same task at a k times finer control step (docs/algorithm.md, "Finer control"):
    `dt` is the env's own divided by k; an episode keeps its length in simulated time (`episode_length` counts
    control steps of the env's own, the VecEnv's `episode_length` is k times that many env steps); each step's
    reward is divided by k, so a return keeps its units; the physics integrates as `host_env.finer_physics` says.
    `StepResult.info` keeps the env's own per-step values (a velocity stays a velocity).

    spread: split a Brax env's physics over this process's CPU devices when there are several and their count
    divides num_envs (`envs/sharding.py`; `VecEnv.devices` says how many it uses). Host backends ignore it.

    Raises ValueError (one line naming the field) on bad input, before building anything.
    Identical arguments return the same VecEnv, so jitted functions of it are compiled once.
    """
    _check_choice("name", name, ENV_NAMES)
    if backend is None:
        backend = DEFAULT_BACKEND[name]
    _check_choice("backend", backend, BACKENDS)
    positive_int("num_envs", num_envs)
    positive_int("episode_length", episode_length)
    time_scale = positive_int("time_scale", time_scale)
    env_steps = int(episode_length) * time_scale
    if backend in HOST_BACKENDS:
        # Not cached: a host env owns worker processes, and a closed one must not be handed out again.
        from envs import host_vec_env

        return host_vec_env.make_host_vec_env(name, backend, int(num_envs), env_steps, time_scale=time_scale)
    return _make_brax(name, backend, int(num_envs), env_steps, bool(spread), time_scale)


@functools.cache
def _make_brax(name: str, backend: str, num_envs: int, episode_length: int, spread: bool = False,
               time_scale: int = 1) -> VecEnv:
    from envs import brax_env  # deferred so `import envs` stays cheap (brax takes ~2 s to import)

    return brax_env.make_vec_env(name, backend, num_envs, episode_length, spread=spread, time_scale=time_scale)


def enable_compilation_cache(path: str | os.PathLike | None = None, min_compile_time_secs: float = 0.0) -> Path:
    """Turns on JAX's persistent compilation cache, so a rerun loads compiled env steps from disk.

    path: None -> $SUSACER_JAX_CACHE if set, else ~/.cache/susacer_jax/jax. Returns the directory used.
    min_compile_time_secs: only programs that took at least this long to compile are stored.
    Works whether or not JAX has compiled anything yet in this process.
    """
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    cache_dir = Path(path or os.environ.get("SUSACER_JAX_CACHE") or DEFAULT_CACHE_DIR).expanduser()
    cache_dir.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(cache_dir))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_time_secs))
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    # JAX decides once per process, at its first compile, whether the cache is on; make it decide again.
    compilation_cache.reset_cache()
    return cache_dir
