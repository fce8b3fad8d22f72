"""Running observation statistics (mean and variance over every observation seen so far) and normalisation.

The moments combine batch by batch with Chan et al.'s parallel formula (as Stable-Baselines3's ``RunningMeanStd``),
starting from mean 0, variance 1 and a pseudo-count ``1e-4`` so that the first batch dominates at once.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

INITIAL_COUNT = 1e-4
CLIP = 10.0  # normalised observations are clipped to [-CLIP, CLIP] (SB3's VecNormalize default)
EPS = 1e-8


class RunningStats(NamedTuple):
    """mean, var: [obs_dim]; count: [] float32 (observations seen plus INITIAL_COUNT)."""

    mean: jax.Array
    var: jax.Array
    count: jax.Array


def init_stats(obs_dim: int) -> RunningStats:
    return RunningStats(jnp.zeros((obs_dim,)), jnp.ones((obs_dim,)), jnp.asarray(INITIAL_COUNT, jnp.float32))


def update_stats(stats: RunningStats, batch: jax.Array) -> RunningStats:
    """The statistics after also seeing ``batch`` [..., obs_dim] (every leading index is one observation)."""
    batch = batch.reshape(-1, batch.shape[-1])
    batch_count = batch.shape[0]
    batch_mean, batch_var = jnp.mean(batch, axis=0), jnp.var(batch, axis=0)
    count = stats.count + batch_count
    delta = batch_mean - stats.mean
    mean = stats.mean + delta * batch_count / count
    m2 = stats.var * stats.count + batch_var * batch_count + delta**2 * stats.count * batch_count / count
    return RunningStats(mean=mean, var=m2 / count, count=count)


def normalize(stats: RunningStats, obs: jax.Array) -> jax.Array:
    """(obs - mean) / sqrt(var + EPS), clipped to [-CLIP, CLIP]: obs [..., obs_dim] -> [..., obs_dim]."""
    return jnp.clip((obs - stats.mean) / jnp.sqrt(stats.var + EPS), -CLIP, CLIP)
