"""Splitting a batch of environments over CPU devices (envs/sharding.py).

The split itself needs a process with several CPU devices, which must be asked for before JAX starts, so those
tests run a short script in a subprocess with two forced host devices.
"""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

from envs import sharding

REPO = Path(__file__).resolve().parents[1]


def test_use_every_core_adds_a_device_count_only_when_xla_flags_has_none(monkeypatch):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1, 2}, raising=False)
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_enable_fast_math=false")
    assert sharding.use_every_core() == 3
    assert os.environ["XLA_FLAGS"] == "--xla_cpu_enable_fast_math=false --xla_force_host_platform_device_count=3"
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=1")
    assert sharding.use_every_core() == 1  # the user's count wins (1: do not split)
    assert os.environ["XLA_FLAGS"] == "--xla_force_host_platform_device_count=1"
    monkeypatch.delenv("XLA_FLAGS")
    assert sharding.use_every_core() == 3 and os.environ["XLA_FLAGS"] == "--xla_force_host_platform_device_count=3"


def test_one_device_means_no_layout():
    assert sharding.env_layout(4) is None  # the test process has one CPU device


SPLIT_SCRIPT = textwrap.dedent("""
    import json, sys
    import jax, jax.numpy as jnp, numpy as np
    sys.path.insert(0, "tests")
    import envs
    from envs import sharding

    assert len(jax.devices()) == 2
    out = {"layout_4": sharding.env_layout(4).devices, "layout_3": sharding.env_layout(3)}
    split = envs.make("hopper", "generalized", num_envs=4, episode_length=20, spread=True)
    plain = envs.make("hopper", "generalized", num_envs=4, episode_length=20)
    actions = jax.random.uniform(jax.random.PRNGKey(1), (30, 4, split.action_size), minval=-1.5, maxval=1.5)

    def rollout(env):
        def body(state, action):
            state, result = env.step(state, action)
            return state, result
        return jax.jit(lambda key: jax.lax.scan(body, env.reset(key), actions))(jax.random.PRNGKey(0))

    (split_state, split_results), (plain_state, plain_results) = rollout(split), rollout(plain)
    out["devices"] = [split.devices, plain.devices]
    out["physics_spec"] = str(jax.tree.leaves(split_state.physics)[0].sharding.spec)
    out["obs_whole"] = bool(split_state.obs.sharding.is_fully_replicated)
    out["results_whole"] = all(x.sharding.is_fully_replicated for x in split_results)
    out["ended"] = int(np.sum(np.asarray(split_results.terminated | split_results.truncated)))
    out["max_difference"] = max(float(np.max(np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64))))
                                for a, b in zip(split_results, plain_results))
    print(json.dumps(out))
""")


def test_split_env_keeps_the_physics_split_and_steps_as_the_unsplit_one():
    """Two forced CPU devices, hopper, 4 envs, 30 steps with episodes ending (length 20): the physics stays split
    along the env axis, what agents read comes back whole, and every step's results equal the one-device env's."""
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    done = subprocess.run([sys.executable, "-c", SPLIT_SCRIPT], cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["layout_4"] == 2 and out["layout_3"] is None  # 3 envs do not split evenly over 2 devices
    assert out["devices"] == [2, 1]
    assert out["physics_spec"] in ("P('envs',)", "PartitionSpec('envs',)")
    assert out["obs_whole"] and out["results_whole"]
    assert out["ended"] >= 4  # every env reached the time limit once: the reset path ran split too
    # Each env's arithmetic is the same on either layout (0.0 measured); 1e-5 leaves room for the rounding of an
    # op that XLA vectorises differently for 2 envs per device than for 4.
    assert out["max_difference"] <= 1e-5, out
