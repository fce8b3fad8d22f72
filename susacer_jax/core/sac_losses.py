"""SAC's update formulas (Haarnoja et al. 2018, "Soft Actor-Critic Algorithms and Applications"), as small pure
functions over a minibatch of B single transitions. Q values of the twin critics are [B, 2]."""

import jax
import jax.numpy as jnp


def soft_q_target(
    reward: jax.Array,
    terminated: jax.Array,
    next_q: jax.Array,
    next_log_prob: jax.Array,
    alpha: jax.Array,
    gamma: jax.Array,
    reward_scale: jax.Array,
) -> jax.Array:
    """y = reward_scale * r + gamma * (1 - terminated) * (min_i Q'_i(s', a') - alpha * log pi(a'|s')), a' ~ pi(s').

    Args:
      reward: [B]; terminated: [B] bool (a truncated step bootstraps: s' is the true final observation there).
      next_q: [B, 2] target critics at (s', a'); next_log_prob: [B] log pi(a'|s').
      alpha, gamma, reward_scale: [] temperature, discount, reward scale.
    Returns: [B], a constant (no gradient flows into the target).
    """
    soft_value = jnp.min(next_q, axis=-1) - alpha * next_log_prob
    target = reward_scale * reward + gamma * (1.0 - terminated.astype(reward.dtype)) * soft_value
    return jax.lax.stop_gradient(target)


def critic_loss(q: jax.Array, target: jax.Array) -> jax.Array:
    """0.5 * sum_i mean_b (Q_i(s, a) - y)^2 over the twin critics. q: [B, 2], target: [B] -> []."""
    return 0.5 * jnp.sum(jnp.mean((q - target[:, None]) ** 2, axis=0))


def actor_loss(log_prob: jax.Array, q: jax.Array, alpha: jax.Array) -> jax.Array:
    """mean_b (alpha * log pi(a~|s) - min_i Q_i(s, a~)), a~ the reparameterised draw. log_prob: [B], q: [B, 2]."""
    return jnp.mean(alpha * log_prob - jnp.min(q, axis=-1))


def temperature_loss(log_alpha: jax.Array, log_prob: jax.Array, target_entropy: float) -> jax.Array:
    """mean_b alpha * (-log pi(a~|s) - target_entropy), alpha = exp(log_alpha), the log-densities constant: its
    gradient raises alpha while the policy's entropy is below the target and lowers it above."""
    return jnp.mean(jnp.exp(log_alpha) * jax.lax.stop_gradient(-log_prob - target_entropy))


def polyak(target_params, online_params, tau: jax.Array):
    """Target network tracking: tau * online + (1 - tau) * target, leaf by leaf."""
    return jax.tree.map(lambda t, o: tau * o + (1.0 - tau) * t, target_params, online_params)
