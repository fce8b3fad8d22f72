"""Distributions: the diagonal Gaussian of SusACER (fixed std) and PPO (learnt, state-independent std, with its
entropy) and the tanh-squashed Gaussian of SAC."""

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


def tanh_log_det_jacobian(pre_tanh: jax.Array) -> jax.Array:
    """sum_k log(1 - tanh(u_k)^2) over the last axis, as 2 (log 2 - u - softplus(-2u)): exact, and finite where
    tanh(u) rounds to +-1."""
    return jnp.sum(2.0 * (math.log(2.0) - pre_tanh - jax.nn.softplus(-2.0 * pre_tanh)), axis=-1)


def tanh_gaussian_sample(key: jax.Array, mean: jax.Array, log_std: jax.Array) -> tuple[jax.Array, jax.Array]:
    """A reparameterised draw a = tanh(mean + std * eps), eps ~ N(0, I), and its log-density
    log N(u; mean, std^2 I) - sum_k log(1 - tanh(u_k)^2) (change of variables through tanh).

    Args: mean, log_std: [..., action_dim]. Returns: (action [..., action_dim] in (-1, 1), log_prob [...]).
    """
    return tanh_gaussian(jax.random.normal(key, mean.shape), mean, log_std)


def tanh_gaussian(noise: jax.Array, mean: jax.Array, log_std: jax.Array) -> tuple[jax.Array, jax.Array]:
    """:func:`tanh_gaussian_sample` with its standard-normal ``noise`` [..., action_dim] given (drawn elsewhere,
    e.g. for all environments at once while each device acts for its own)."""
    std = jnp.exp(log_std)
    pre_tanh = mean + std * noise
    log_prob = gaussian_log_prob(pre_tanh, mean, std) - tanh_log_det_jacobian(pre_tanh)
    return jnp.tanh(pre_tanh), log_prob
