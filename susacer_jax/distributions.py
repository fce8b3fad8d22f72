"""Diagonal Gaussian log-density (SusACER: a fixed std) and entropy (PPO: a learnt, state-independent std)."""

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


def gaussian_entropy(log_std: jax.Array) -> jax.Array:
    """Entropy of N(mean, diag(exp(log_std))^2), independent of the mean: sum_k log_std_k + 0.5 log(2 pi e).

    Args: log_std: [..., action_dim]. Returns: [...].
    """
    return jnp.sum(log_std + 0.5 * math.log(2 * math.pi * math.e), axis=-1)
