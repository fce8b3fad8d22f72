"""Splitting one batch of environments over the CPU devices of this process, one device per core.

On a CPU, XLA runs a vmapped physics step of one device on about one core: hopper (generalized, 64 envs) kept
2 cores little more than one busy. Split into one CPU device per core (``--xla_force_host_platform_device_count``,
which :func:`use_every_core` sets before JAX starts), a program whose physics state carries a sharding constraint
over those devices steps each device's share of the environments on its own core, so a vector step of many small
environments runs on every core instead of one (measured: docs/benchmarks.md, "Device splitting").

The physics state is split, and it stays split from step to step (it is the scan's carry). What an agent
reads from a step (observations, rewards, the end-of-episode flags) is gathered whole onto every device, so the
agent acts the same on every device. Gathering the physics state as well after every step cancelled the gain.
The trainers act per device instead, under :func:`per_device`: each device steps its own environments
(``VecEnv.share``) with nothing gathered until it returns; PPO for a whole rollout, the off-policy algorithms for
each collection step (their devices meet at every gradient step's mean anyway). ``env.step`` on a split env
remains for code that reads every environment at every step.
The replay buffer ([rows, num_envs, ...]) is split by environment as the physics is
(``EnvLayout.stacked``, used by ``susacer_jax.algos.parallel.keep_split``), and the off-policy updates are data
parallel as Brax's trainers are (:func:`mean_over_devices`): each device samples its share of a minibatch from its
own environments' columns, computes the loss and gradients of that share, the gradients are averaged across the
devices, and the optimiser step runs on every device. A minibatch sampled per device is faster than one sampled
whole and split along its batch axis by XLA's partitioner, which in turn is faster than the whole minibatch on
every device: each device then reads only its own columns of the buffer and the devices meet once, at the
gradients' mean (measured: docs/benchmarks.md, "Device splitting").

The split does not change an environment's numbers: 30 hopper steps with resets, split over 2 devices and on one,
agree to the last bit (tests/test_sharding.py). A whole training run differs from a one-device run: a split
minibatch is drawn per device (another random stream) and its gradients are summed in another order. A run is
reproducible for a given device count; XLA_FLAGS=--xla_force_host_platform_device_count=1 turns the split off.
"""

from __future__ import annotations

import os
from typing import Any, NamedTuple

HOST_DEVICE_FLAG = "--xla_force_host_platform_device_count"
ENV_AXIS = "envs"  # the mesh axis the environments are split along


class EnvLayout(NamedTuple):
    """Where a batch of environments lives: ``split`` along its leading (environment) axis over the devices, or
    ``whole`` on every device."""

    split: Any  # jax.sharding.NamedSharding, PartitionSpec("envs"): [num_envs, ...] split by environment
    whole: Any  # jax.sharding.NamedSharding, PartitionSpec()
    devices: int

    @property
    def stacked(self) -> Any:
        """PartitionSpec(None, "envs") on the same devices: [rows, num_envs, ...] (a replay buffer) split by
        environment."""
        from jax.sharding import NamedSharding, PartitionSpec

        return NamedSharding(self.split.mesh, PartitionSpec(None, ENV_AXIS))


def use_every_core() -> int:
    """Give this process one CPU device per core it may run on, unless XLA_FLAGS already sets the count.

    Must run before JAX initialises its backends (the first ``jax.devices()`` or computation); afterwards it has no
    effect. Returns the device count asked for (or the one XLA_FLAGS already holds). It only changes the CPU
    platform: on a GPU machine JAX's default devices stay the GPUs.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    for flag in flags.split():
        if flag.startswith(HOST_DEVICE_FLAG + "="):
            return int(flag.split("=", 1)[1])
    cores = core_count()
    os.environ["XLA_FLAGS"] = f"{flags} {HOST_DEVICE_FLAG}={cores}".strip()
    return cores


def core_count() -> int:
    """The CPU cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def env_layout(num_envs: int) -> EnvLayout | None:
    """The layout that splits ``num_envs`` environments evenly over this process's CPU devices, or None when there
    is nothing to split: one device, devices that are not CPUs, or a count that does not divide ``num_envs``."""
    import jax
    import numpy as np
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    devices = jax.devices()
    if devices[0].platform != "cpu" or len(devices) < 2 or num_envs % len(devices):
        return None
    mesh = Mesh(np.array(devices), (ENV_AXIS,))
    return EnvLayout(NamedSharding(mesh, PartitionSpec(ENV_AXIS)), NamedSharding(mesh, PartitionSpec()), len(devices))


def mean_over_devices(fn: Any, layout: EnvLayout, columns: Any, whole: Any) -> Any:
    """``fn(columns, whole, device)`` run on every device of ``layout``, its outputs averaged over the devices.

    columns: a pytree of [rows, num_envs, ...] leaves split by environment (``EnvLayout.stacked``); each device's call
    sees its own environments' columns, [rows, num_envs / devices, ...], and nothing moves between devices.
    whole: a pytree every device holds whole (parameters, scalars, keys). device: [] int32, this device's index.
    fn returns a pytree of float arrays, each a mean over that device's share (a loss, a gradient); the result is
    their mean over the devices, whole on every device: with equal shares, the mean over the whole minibatch.
    """
    import jax
    from jax.sharding import PartitionSpec

    def on_device(columns, whole):
        return jax.lax.pmean(fn(columns, whole, jax.lax.axis_index(ENV_AXIS)), ENV_AXIS)

    specs = (jax.tree.map(lambda _: PartitionSpec(None, ENV_AXIS), columns),
             jax.tree.map(lambda _: PartitionSpec(), whole))
    # check_vma=False: with JAX's replication checks on, differentiating inside fn with respect to a whole input
    # (the parameters) sums the gradient over the devices already (the transpose of its implicit broadcast), so
    # the pmean above would return the sum (tests/test_sharding.py compares with the mean worked out by hand).
    return jax.shard_map(on_device, mesh=layout.split.mesh, in_specs=specs, out_specs=PartitionSpec(),
                         check_vma=False)(columns, whole)


def per_device(fn: Any, env: Any, per_env: Any, whole: Any) -> tuple[Any, Any, Any]:
    """``fn(env_share, per_env_share, whole, device)`` on every device of a split env, each on its own
    environments alone; on an env that is not split, ``fn(env, per_env, whole, 0)``.

    env: a VecEnv; where it is split (``env.layout``), each device runs ``fn`` with ``env.share`` (the same env for
    its num_envs / devices environments) and nothing moves between the devices until ``fn`` returns.
    per_env: a pytree of [num_envs, ...] leaves (an EnvState, per-env returns); device d's call sees rows
    [d * n, (d + 1) * n), n = num_envs / devices. whole: a pytree every device holds whole (parameters, keys).
    fn returns (per_env [n, ...] leaves, per_step [T, n, ...] leaves, totals: scalars to sum over the devices); the
    result puts the devices' shares back together: ([num_envs, ...], [T, num_envs, ...], totals summed).

    Why: stepping a split env through ``env.step`` gathers what an agent reads whole onto every device at every
    step, and decides the pool redraw across devices, so every step waits for the slower device. A rollout per
    device waits once, and runs as fast as the bare split physics (measured: docs/benchmarks.md, "Device
    splitting").
    """
    import jax
    from jax.sharding import PartitionSpec

    if env.layout is None:
        return fn(env, per_env, whole, 0)

    def on_device(per_env, whole):
        carry, steps, totals = fn(env.share, per_env, whole, jax.lax.axis_index(ENV_AXIS))
        return carry, steps, jax.lax.psum(totals, ENV_AXIS)

    split = jax.tree.map(lambda _: PartitionSpec(ENV_AXIS), per_env)
    out_specs = (PartitionSpec(ENV_AXIS), PartitionSpec(None, ENV_AXIS), PartitionSpec())
    # check_vma=False: JAX's replication checks reject Brax's physics inside shard_map (a jaxopt loop's `cond` whose
    # branches differ in what varies across devices).
    return jax.shard_map(on_device, mesh=env.layout.split.mesh, in_specs=(split, PartitionSpec()),
                         out_specs=out_specs, check_vma=False)(per_env, whole)


def device_rows(whole: Any, device: Any, rows: int) -> Any:
    """Device ``device``'s rows [device * rows, (device + 1) * rows) of an array drawn whole on every device (inside
    :func:`per_device`, where ``rows`` is ``env.share.num_envs``): each device draws the same numbers for all
    environments and keeps its own, so a split run acts as a run on one device does."""
    import jax

    return jax.lax.dynamic_slice_in_dim(whole, device * rows, rows)


def constrain(tree: Any, sharding: Any) -> Any:
    """``tree`` with every leaf laid out as ``sharding`` (inside jit); unchanged when ``sharding`` is None."""
    import jax

    return tree if sharding is None else jax.lax.with_sharding_constraint(tree, sharding)
