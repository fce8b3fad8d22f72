"""The environment interface the training loop is written against.

Every backend (Brax on accelerators now, host simulators such as PyBullet later) produces a `VecEnv`:
a bundle of pure, jittable functions over batched pytrees plus the static facts about the env.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import jax

# Host simulators (Gymnasium: PyBullet, MuJoCo), stepped on the CPU behind io_callback (envs/host_vec_env.py).
# host_env imports nothing of this package (its worker processes load it alone), so this is no circle.
from envs.host_env import HOST_BACKENDS

ENV_NAMES = ("ant", "halfcheetah", "hopper", "walker2d", "inverted_pendulum", "inverted_double_pendulum")

# Physics pipelines of Brax (all jittable, run on the JAX device).
BRAX_BACKENDS = ("mjx", "generalized", "positional", "spring")

# Every backend `envs.make` accepts.
BACKENDS = BRAX_BACKENDS + HOST_BACKENDS


class EnvState(NamedTuple):
    """Everything that changes between steps; every leaf is batched over num_envs."""

    physics: Any  # the backend's own state pytree (for Brax: brax.envs.State), leaves [num_envs, ...]
    obs: jax.Array  # [num_envs, obs_dim] float32, the observation to act on now
    episode_step: jax.Array  # [num_envs] int32, steps taken in the current episode
    key: jax.Array  # [num_envs] PRNG keys (raw uint32 keys are [num_envs, 2]): each slot's chain of episode starts
    reset_pool: Any = None  # backend-specific precomputed fresh episode starts (Brax "pool" resets), or None


class StepResult(NamedTuple):
    """What one batched step reports; the transition is (state.obs, action, reward, final_obs)."""

    obs: jax.Array  # [num_envs, obs_dim] float32, observation to act on next (the reset obs where an episode ended)
    reward: jax.Array  # [num_envs] float32
    terminated: jax.Array  # [num_envs] bool: the MDP ended (fell over); bootstrap with 0
    truncated: jax.Array  # [num_envs] bool: time limit hit and not terminated; bootstrap from final_obs
    final_obs: jax.Array  # [num_envs, obs_dim] float32, the observation this step reached (equals obs
    #                       unless the episode ended, where obs is already the next episode's first one)
    # The env's own parts of the step: {name: [num_envs] float32}, e.g. Brax's reward_forward, reward_healthy and
    # x_velocity, PyBullet's alive, progress and electricity_cost ({} where an env reports none; `info_names`).
    info: Any = None


@dataclasses.dataclass(frozen=True)
class VecEnv:
    """`num_envs` copies of one environment, stepped in lockstep, resetting themselves when they end.

    reset(key) -> EnvState                       key: one PRNG key; pure, jittable
    step(state, action) -> (EnvState, StepResult) action: [num_envs, action_size]; Brax backends clip it to
                                                  [action_low, action_high], host backends hand it to the
                                                  simulator as it is (host_env.py); jittable
    """

    name: str
    backend: str
    num_envs: int
    obs_size: int
    action_size: int
    episode_length: int  # env steps
    dt: float  # simulated seconds per env step
    reset: Callable[[jax.Array], EnvState]
    step: Callable[[EnvState, jax.Array], tuple[EnvState, StepResult]]
    action_low: float = -1.0
    action_high: float = 1.0
    layout: Any = None  # envs.sharding.EnvLayout the physics state is split by, or None (not split)
    # A split env's per-device share: the same env for num_envs / devices environments, not split; stepped by code
    # that runs on each device alone (envs.sharding.per_device). None when the env is not split.
    share: VecEnv | None = None
    info_names: tuple[str, ...] = ()  # the keys of StepResult.info, in order
    # The host simulator behind a host-backend env (envs.host_env.HostVecEnv: its processes, close()); None for
    # the Brax backends, whose whole state is in EnvState.
    host: Any = None
    # k of a k times finer control step than the env's own (envs.make): dt, episode_length and rewards are scaled.
    time_scale: int = 1

    @property
    def devices(self) -> int:
        """CPU devices the physics state is split over (envs/sharding.py); 1 when it is not split."""
        return 1 if self.layout is None else self.layout.devices
