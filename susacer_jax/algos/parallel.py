"""The one place where the algorithms meet the devices: everything else in ``algos/`` is one-device code.

Where a run's environments are split over several CPU devices (``env.layout``; envs/sharding.py, one device per
core), Brax's trainers keep the device logic at the top of ``train()`` and their acting and losses never see a
device. The same holds here, with three wrappers:

- :func:`on_env_shares` runs an acting function written for one device on each device's own environments
  (collection steps, PPO's rollout). Random numbers are drawn for all environments and each device takes its rows,
  so a split run acts exactly as a run on one device does.
- :func:`minibatch_gradients` makes an off-policy gradient step data parallel, as Brax's trainers are: each device
  draws its share of the minibatch from its own environments' columns of the buffer, and the gradients are
  averaged over the devices.
- :func:`keep_split` and :func:`gathered` say where an array lives between the two: a replay buffer split by
  environment as the physics is, a rollout gathered whole for an update that runs whole on every device.

On one device (``env.layout is None``) each wrapper is the plain call.
"""

from collections.abc import Callable
from typing import Any

import jax

from envs import VecEnv, sharding
from susacer_jax.core import replay


def on_env_shares(act: Callable, env: VecEnv, per_env: Any, shared: Any) -> tuple[Any, Any, Any]:
    """``act(env, per_env, shared, rows) -> (per_env, per_step, totals)`` on every environment, one-device code.

    per_env: a pytree of [num_envs, ...] leaves that stays with its environments (an EnvState, the sustain state,
    running returns). shared: what every environment reads (parameters, the schedule, random numbers drawn for all
    environments). ``rows(x)`` gives the rows of an array drawn for all environments ([num_envs, ...]) that belong to
    the environments ``act`` was given: act draws its noise for all environments and takes ``rows`` of it, so a
    split run acts exactly as a run on one device does. act returns per_env [n, ...], per_step [T, n, ...] and
    totals (scalars summed over environments), n the environments it was given.

    On one device ``act`` gets ``env`` and ``rows`` is the identity. On a split env, each device calls ``act`` with
    ``env.share``, its own rows of per_env and its rows of ``rows``, and nothing moves between the devices until it
    returns (``sharding.per_device``): stepping a split env through one ``env.step`` would gather what the agent
    reads after every step and wait for the slower device each time (measured: docs/benchmarks.md, "Device
    splitting").
    """

    def on_device(env_share: VecEnv, per_env, shared, device):
        return act(env_share, per_env, shared, lambda x: sharding.device_rows(x, device, env_share.num_envs))

    return sharding.per_device(on_device, env, per_env, shared)


def minibatch_gradients(env: VecEnv, buffer: replay.ReplayState, learner: Any, batch_size: int, sample: Callable,
                        gradients: Callable, sample_key: jax.Array, gradient_key: jax.Array) -> Any:
    """``gradients(learner, sample(buffer, sample_key, batch_size), gradient_key)``: a pytree of means over the
    minibatch (gradients, metrics).

    learner: what the gradients read besides the batch (parameters, optimiser states, counters, hyperparameters),
    without the per-environment parts of a train state.

    Where the environments are split over several devices and their count divides ``batch_size``, device d draws
    batch_size / devices samples from its own environments' columns of the buffer with ``fold_in(sample_key, d)``,
    computes ``gradients`` on them with ``fold_in(gradient_key, d)``, and the results are averaged over the
    devices (``sharding.mean_over_devices``). The minibatch is then stratified by device (each device's
    environments give exactly their share): every stored step is still drawn with the same probability when the
    sampler is uniform over stored steps (SAC), and agent-step starts (SusACER) are uniform within each device's
    environments, whose agent-step counts differ only by the sustain process's noise. Sampling the whole minibatch
    and letting XLA's partitioner split it was slower (measured: docs/benchmarks.md, "Device splitting").
    """
    layout = env.layout
    if layout is None or batch_size % layout.devices:
        return gradients(learner, sample(buffer, sample_key, batch_size), gradient_key)

    def on_device(data, whole, device):
        learner, buffer, sample_key, gradient_key = whole
        batch = sample(buffer._replace(data=data), jax.random.fold_in(sample_key, device), batch_size // layout.devices)
        return gradients(learner, batch, jax.random.fold_in(gradient_key, device))

    whole = (learner, buffer._replace(data=None), sample_key, gradient_key)
    return sharding.mean_over_devices(on_device, layout, buffer.data, whole)


def keep_split(env: VecEnv, stored: replay.ReplayState) -> replay.ReplayState:
    """The buffer laid out as the environments are: on a split env each device holds its own environments' columns,
    so it writes only its share of a vector step and keeps its share of the memory. Unchanged on one device.

    Applied after every write too: left to itself, XLA's partitioner chose a different layout for the buffer inside
    the training loop than at its ends and moved the whole buffer between them, which more than halved the rate of
    collection (measured: docs/benchmarks.md, "Device splitting")."""
    if env.layout is None:
        return stored
    return stored._replace(data=sharding.constrain(stored.data, env.layout.stacked))


def gathered(env: VecEnv, tree: Any) -> Any:
    """``tree`` whole on every device; unchanged on one device.

    PPO's rollout, before its update: the update runs whole on every device. With 64-64 networks and 80
    minibatches per rollout the cross-device sums of a split minibatch cost more than they save (split along its
    batch axis by XLA's partitioner, a run was slower than with the minibatch whole), and a shuffle within each
    device's own environments, so that no sample moves between devices (Brax's pmapped layout), did not help either:
    one rollout's update was slower split than whole (measured: docs/benchmarks.md, "Device splitting")."""
    return sharding.constrain(tree, env.layout and env.layout.whole)
