"""Diagonal Gaussian log-density, the only distribution SusACER needs (its std is fixed, not learnt)."""

import math

import jax
import jax.numpy as jnp


def gaussian_log_prob(action: jax.Array, mean: jax.Array, std: jax.Array) -> jax.Array:
    """log N(action; mean, std^2 I) summed over the last axis.

    Args:
      action, mean: [..., action_dim].
      std: scalar or broadcastable to [..., action_dim].
    Returns: [...].
    """
    z = (action - mean) / std
    log_std = jnp.broadcast_to(jnp.log(std), action.shape)
    return jnp.sum(-0.5 * z**2 - log_std - 0.5 * math.log(2 * math.pi), axis=-1)
