"""Small pure pieces every algorithm's training chunk uses (off-policy SusACER/SAC through ``off_policy``, and PPO):
episode-return bookkeeping, a finiteness check, an Adam step whose learning rate is a (swept) array and the
linear step-size schedule."""

from typing import Any

import jax
import jax.numpy as jnp
import optax


def track_episodes(
    episode_return: jax.Array, reward: jax.Array, ended: jax.Array
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Add one vector step's reward to the running training returns and collect the episodes it ended.

    Args: episode_return, reward: [num_envs]; ended: [num_envs] bool (terminated or truncated).
    Returns: (running returns after the step [num_envs], sum of the finished returns [], finished episodes []).
    """
    episode_return = episode_return + reward
    finished_sum = jnp.sum(jnp.where(ended, episode_return, 0.0))
    return jnp.where(ended, 0.0, episode_return), finished_sum, jnp.sum(ended)


def swept_arrays(hyper_type: type, **values: float) -> Any:
    """An algorithm's Hyper (a NamedTuple of swept numbers) with every value as a float32 array ([] for one run)."""
    return hyper_type(**{k: jnp.asarray(v, jnp.float32) for k, v in values.items()})


def linear_decay(cycles_done: jax.Array, total_cycles: int) -> jax.Array:
    """The step-size multiplier of a linear schedule (CleanRL's and SB3's): ``1 - r / R`` at the r-th cycle (from 0)
    of R, so the last planned cycle steps with 1 / R; cycles past R (a budget rounded up to whole evaluations) keep
    1 / R, so the step never reaches zero. R comes from total_timesteps, so a run resumed with a larger budget
    anneals over the new R from where it is.

    Args: cycles_done: [] int, cycles completed before this one; total_cycles: R >= 1. Returns: [] float32.
    """
    return jnp.maximum(1.0 - cycles_done / total_cycles, 1.0 / total_cycles)


def all_finite(tree: Any) -> jax.Array:
    """[] bool: every leaf of ``tree`` is free of NaN and infinity."""
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)]))


def adam_step(
    optimizer: optax.GradientTransformation, params: Any, opt_state: Any, grads: Any, learning_rate: jax.Array
) -> tuple[Any, Any]:
    """params - learning_rate * direction, where ``optimizer`` (Adam, without a learning rate) gives the direction.

    The learning rate multiplies the direction here, not inside optax, so that it can be a swept array.
    """
    direction, opt_state = optimizer.update(grads, opt_state, params)
    params = jax.tree.map(lambda p, u: p - learning_rate * u, params, direction)
    return params, opt_state
