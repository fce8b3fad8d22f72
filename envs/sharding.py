"""Splitting one batch of environments over the CPU devices of this process, one device per core.

On a CPU, XLA runs a vmapped physics step of one device on about one core: hopper (generalized, 64 envs) kept
2 cores 1.2 busy. Split into one CPU device per core (``--xla_force_host_platform_device_count``, which
:func:`use_every_core` sets before JAX starts), a program whose physics state carries a sharding constraint over
those devices steps each device's share of the environments on its own core. Measured on 2 cores (Xeon @ 2.00 GHz,
hopper generalized, 64 envs, 32-step scans, median of 7 rounds): 2320 env steps/s on one device, 3837 split.

The physics state is split, and it stays split from step to step (it is the scan's carry). What an agent
reads from a step (observations, rewards, the end-of-episode flags) is gathered whole onto every device, so the
agent acts the same on every device. Gathering the physics state as well after every step cancelled the gain
(2144 vs 2216 env steps/s). The agents' minibatches are split too (:func:`split_batch`):
each device computes the loss and gradients of its share of a minibatch, XLA sums the gradients across the devices,
and the optimiser step runs on every device. Measured on the same 2 cores (hopper, 64 envs of replay, batch 256,
MLPs 256-256, median of 7 rounds of 64 updates): SAC 24.3 ms per update with the minibatch whole, 14.9 split;
SusACER (n 4) 18.5 and 12.7. The replay buffer ([rows, num_envs, ...]) is split by environment as the physics is
(``EnvLayout.stacked``, used by ``susacer_jax.algos.off_policy.split_by_env``).

The split does not change an environment's numbers: 30 hopper steps with resets, split over 2 devices and on one,
agree to the last bit (tests/test_sharding.py). A whole training run differs in the last bits from a one-device
run, because a split minibatch sums its losses and gradients in another order, and training amplifies the
difference. A run is reproducible for a given device count; XLA_FLAGS=--xla_force_host_platform_device_count=1
turns the split off.
"""

from __future__ import annotations

import os
from typing import Any, NamedTuple

HOST_DEVICE_FLAG = "--xla_force_host_platform_device_count"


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

        return NamedSharding(self.split.mesh, PartitionSpec(None, "envs"))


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
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    os.environ["XLA_FLAGS"] = f"{flags} {HOST_DEVICE_FLAG}={cores}".strip()
    return cores


def env_layout(num_envs: int) -> EnvLayout | None:
    """The layout that splits ``num_envs`` environments evenly over this process's CPU devices, or None when there
    is nothing to split: one device, devices that are not CPUs, or a count that does not divide ``num_envs``."""
    import jax
    import numpy as np
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    devices = jax.devices()
    if devices[0].platform != "cpu" or len(devices) < 2 or num_envs % len(devices):
        return None
    mesh = Mesh(np.array(devices), ("envs",))
    return EnvLayout(NamedSharding(mesh, PartitionSpec("envs")), NamedSharding(mesh, PartitionSpec()), len(devices))


def split_batch(tree: Any, layout: EnvLayout | None) -> Any:
    """A minibatch ``tree`` (leaves [batch, ...]) split along its leading axis over ``layout``'s devices (inside
    jit), so that each device computes the loss and gradients of its share; XLA then sums the gradients across
    devices. Unchanged when ``layout`` is None or a leading axis does not divide evenly."""
    import jax

    if layout is None or any(leaf.shape[0] % layout.devices for leaf in jax.tree.leaves(tree)):
        return tree
    return constrain(tree, layout.split)


def constrain(tree: Any, sharding: Any) -> Any:
    """``tree`` with every leaf laid out as ``sharding`` (inside jit); unchanged when ``sharding`` is None."""
    import jax

    return tree if sharding is None else jax.lax.with_sharding_constraint(tree, sharding)
