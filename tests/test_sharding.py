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

import pytest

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


UPDATE_SCRIPT = textwrap.dedent("""
    import dataclasses, json, sys
    import jax, jax.numpy as jnp, numpy as np
    import envs
    from susacer_jax.algos import acer, sac

    split_env = envs.make("inverted_pendulum", "generalized", num_envs=4, episode_length=20, spread=True)
    whole_env = dataclasses.replace(split_env, layout=None)  # the same physics; the agent's minibatch not split
    small = dict(hidden_sizes=(32, 32), batch_size=16, capacity_per_env=64, learning_starts=0)
    agents = {
        "sac": (sac.make_sac, sac.SacConfig(**small), sac.make_hyper(
            e0=1.0, te=1.0, actor_lr=3e-4, critic_lr=3e-4, alpha_lr=3e-4, tau=0.005, gamma=0.99, reward_scale=1.0)),
        "acer": (acer.make_acer, acer.AcerConfig(n=4, **small), acer.make_hyper(
            e0=3.0, te=1e5, actor_lr=3e-5, critic_lr=1e-4, b=2.0, sigma0=0.3, gamma=0.99, bound_penalty=0.1)),
    }
    out = {}
    for name in sys.argv[1:]:
        make, config, hyper = agents[name]
        split, whole = make(split_env, config), make(whole_env, config)
        state = jax.jit(split.init)(jax.random.PRNGKey(0), hyper)
        state = jax.jit(lambda s: jax.lax.scan(lambda s, _: split.collect_step(s), s, None, length=12)[0])(state)
        out["buffer_spec"] = str(state.replay.data.obs.sharding.spec)  # [rows, num_envs, obs_dim]
        results, reduces = {}, {}
        for label, agent in (("split", split), ("whole", whole)):
            compiled = jax.jit(agent.update).lower(state).compile()
            # the [32, 32] hidden layer's gradient summed across the devices: the minibatch was split
            lines = compiled.as_text().splitlines()
            reduces[label] = any("all-reduce(" in line and "f32[32,32]" in line for line in lines)
            results[label] = compiled(state)
        (split_state, split_metrics), (whole_state, whole_metrics) = results["split"], results["whole"]
        params = lambda s: jax.tree.leaves((s.actor_params, s.critic_params))
        out[name] = {
            "all_reduce": reduces,
            "metric_rel": max(float(abs(split_metrics[k] - whole_metrics[k]) / max(abs(whole_metrics[k]), 1.0))
                              for k in whole_metrics if whole_metrics[k].dtype != bool),
            "param_abs": max(float(jnp.max(jnp.abs(a - b))) for a, b in zip(params(split_state), params(whole_state))),
            "param_moved": max(float(jnp.max(jnp.abs(a - b))) for a, b in zip(params(split_state), params(state))),
        }
    print(json.dumps(out))
""")


@pytest.mark.parametrize("algo", ["sac", pytest.param("acer", marks=pytest.mark.slow)])
def test_split_minibatch_sums_gradients_over_devices_and_matches_the_unsplit_update(algo):
    """Two forced CPU devices: SAC's and ACER's update with their minibatch split over the devices
    (``sharding.split_batch``) compile to a program that sums the hidden layer's gradient across the devices (each
    device computes the loss and gradients of its half), and give the same losses and parameters as the unsplit
    update, which sums no gradient across devices; the replay buffer is split by environment. SAC runs by default,
    ACER (a subprocess of about a minute) in the slow suite.

    Tolerances: the split only reorders float32 sums over a minibatch of 16, so losses agree to 1e-4 relative to
    max(|loss|, 1) (16 roundings of 6e-8 each is 1e-6; the margin is for the nonlinear losses; the floor of 1 is
    for losses near 0, whose rounding is absolute). Adam's first step moves a parameter by about
    lr * g / (|g| + eps), whose change under a relative gradient error r is at most lr * r / 4; with r <= 1e-2 and
    lr <= 3e-4 that is under 1e-6, plus the float32 rounding of the parameter itself (about 6e-8 at |p| ~ 1). A
    device's half of the minibatch lost or counted twice would move the losses by far more.
    """
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    done = subprocess.run([sys.executable, "-c", UPDATE_SCRIPT, algo], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    figures = out[algo]
    assert figures["all_reduce"] == {"split": True, "whole": False}, figures
    assert figures["metric_rel"] <= 1e-4, figures
    assert figures["param_abs"] <= 2e-6, figures
    assert figures["param_moved"] >= 1e-5, figures  # the update did change the parameters
    # the replay buffer is split by environment, as the physics is
    assert out["buffer_spec"] in ("P(None, 'envs')", "PartitionSpec(None, 'envs')"), out
