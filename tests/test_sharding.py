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
    out["results_whole"] = all(x.sharding.is_fully_replicated for x in jax.tree.leaves(split_results))
    out["ended"] = int(np.sum(np.asarray(split_results.terminated | split_results.truncated)))
    out["max_difference"] = max(float(np.max(np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64))))
                                for a, b in zip(jax.tree.leaves(split_results), jax.tree.leaves(plain_results)))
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
    import json, re, sys
    import jax, jax.numpy as jnp, numpy as np
    import envs
    from susacer_jax.algos import acer, off_policy, sac

    split_env = envs.make("inverted_pendulum", "generalized", num_envs=4, episode_length=20, spread=True)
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
        agent = make(split_env, config)
        sample, gradients = agent.sample_minibatch, agent.gradients  # what the agent's update hands over
        state = jax.jit(agent.init)(jax.random.PRNGKey(0), hyper)
        state = jax.jit(lambda s: jax.lax.scan(lambda s, _: agent.collect_step(s), s, None, length=12)[0])(state)
        out["buffer_spec"] = str(state.replay.data.obs.sharding.spec)  # [rows, num_envs, obs_dim]
        sample_key, gradient_key = jax.random.split(jax.random.PRNGKey(7))
        split = jax.jit(lambda s: off_policy.minibatch_gradients(split_env, s, 16, sample, gradients, sample_key,
                                                                 gradient_key)).lower(state).compile()
        got = split(state)

        # By hand, on whole arrays: device d draws 8 samples from its own environments' columns (2d, 2d + 1) with
        # fold_in(key, d); the result is the mean of the two halves' gradients.
        learner = state._replace(**{field: None for field in off_policy.PER_ENV_FIELDS})
        def half(d):
            columns = jax.tree.map(lambda x: x[:, 2 * d:2 * d + 2], state.replay.data)
            batch = sample(state.replay._replace(data=columns), jax.random.fold_in(sample_key, d), 8)
            return gradients(learner, batch, jax.random.fold_in(gradient_key, d))
        halves = [jax.jit(lambda s, d=d: half(d))(state) for d in (0, 1)]
        expected = jax.tree.map(lambda a, b: (a + b) / 2, *halves)
        # the relative error of each leaf against its largest entry
        errors = [float(jnp.max(jnp.abs(a - b)) / jnp.maximum(jnp.max(jnp.abs(b)), 1e-6))
                  for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(expected))]
        # the halves differ (each device sampled its own data), so matching their mean is not matching either half
        half_gap = max(float(jnp.max(jnp.abs(a - b))) for a, b in zip(jax.tree.leaves(halves[0]), jax.tree.leaves(got)))

        compiled = jax.jit(agent.update).lower(state).compile()
        lines = compiled.as_text().splitlines()
        new_state, _ = compiled(state)
        out[name] = {
            "relative_error": max(errors),
            "half_gap": half_gap,
            # the [32, 32] hidden layer's gradient averaged across the devices
            "all_reduce": any("all-reduce(" in line and "f32[32,32]" in line for line in lines),
            # no collective moves a [64 rows, ...] block of the buffer between devices
            "buffer_moved": any(re.search(r"(all-gather|all-to-all|collective-permute)\\(", line) and "[64," in line
                                for line in lines),
            "param_moved": max(float(jnp.max(jnp.abs(a - b))) for a, b in zip(
                jax.tree.leaves((new_state.actor_params, new_state.critic_params)),
                jax.tree.leaves((state.actor_params, state.critic_params)))),
        }
    print(json.dumps(out))
""")


@pytest.mark.parametrize("algo", ["sac", pytest.param("acer", marks=pytest.mark.slow)])
def test_split_update_samples_each_devices_environments_and_averages_their_gradients(algo):
    """Two forced CPU devices, 4 environments: SAC's and ACER's minibatch gradients (``off_policy.
    minibatch_gradients``) equal, by hand on whole arrays, the mean of two halves, half h drawn from environments
    2h and 2h + 1 with the key folded with h; the update's program averages the hidden layer's gradient across the
    devices, never moves a block of the replay buffer between them, and moves the parameters. The buffer is split
    by environment. SAC runs by default, ACER (a subprocess of about a minute) in the slow suite.

    Tolerance: both sides do the same float32 arithmetic on the same 8 samples per half, which XLA may vectorise
    differently on one device than on two; 1e-4 of each leaf's largest entry leaves 100x the rounding of sums over
    8 terms. A half counted twice, a sum instead of a mean, or both devices drawing from the same columns or with
    the same key would change the result by about the size of the gradient itself (``half_gap``).
    """
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    done = subprocess.run([sys.executable, "-c", UPDATE_SCRIPT, algo], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    figures = out[algo]
    assert figures["relative_error"] <= 1e-4, figures
    assert figures["half_gap"] >= 1e-3, figures  # the comparison can tell the mean from one half
    assert figures["all_reduce"] and not figures["buffer_moved"], figures
    assert figures["param_moved"] >= 1e-5, figures  # the update did change the parameters
    # the replay buffer is split by environment, as the physics is
    assert out["buffer_spec"] in ("P(None, 'envs')", "PartitionSpec(None, 'envs')"), out


PPO_ROLLOUT_SCRIPT = textwrap.dedent("""
    import json
    import jax, numpy as np
    import envs
    from susacer_jax.algos import ppo

    assert len(jax.devices()) == 2
    config = ppo.PpoConfig(num_envs=4, horizon=30, minibatch_size=40, epochs=1, hidden_sizes=(16,))
    hyper = ppo.make_hyper(lr=3e-4, clip=0.2, gae_lambda=0.95, gamma=0.99, target_kl=float("inf"),
                           value_clip=float("inf"), entropy_coef=0.0)
    out, results = {}, {}
    for spread in (True, False):
        env = envs.make("hopper", "generalized", num_envs=4, episode_length=7, spread=spread)
        agent = ppo.make_ppo(env, config)
        state = jax.jit(agent.init)(jax.random.PRNGKey(0), hyper)
        new_state, rollout, info = jax.jit(agent.rollout)(state)
        results[spread] = (rollout, info, new_state.env_state.obs, new_state.episode_return)
        out[f"devices_{spread}"] = env.devices
    split, whole = results[True], results[False]
    out["rollout_spec"] = str(split[0].obs.sharding.spec)
    ends = np.asarray(whole[0].terminated | whole[0].truncated)  # [30, 4]
    out["ends_per_env"] = ends.sum(axis=0).tolist()
    # per leaf, the largest difference relative to max(1, |value|)
    out["max_relative_difference"] = max(
        float(np.max(np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64)) / np.maximum(1.0, np.abs(b))))
        for a, b in zip(jax.tree.leaves(split), jax.tree.leaves(whole)))
    print(json.dumps(out))
""")


def test_ppo_rollout_per_device_equals_the_one_device_rollout():
    """Two forced CPU devices, hopper, 4 envs, a PPO rollout of 30 steps with episodes of at most 7 steps: each
    device steps its own two environments for the whole rollout (``sharding.per_device``), the rollout comes back
    split by environment, and it equals the rollout of one device: the same actions (each device takes its rows of
    the noise drawn for all four), the same episode starts although each device redraws its own share of the reset
    pool at its own steps, and the same summed episode counts.

    Tolerance: the physics of 2 envs per program rounds differently from that of 4 (up to 2e-5 of the values on an
    AVX2 CPU, 1.1e-4 on an AVX-512 one); 1e-3 relative leaves room, while a wrong row of noise moves actions by O(1)
    and a wrong start moves the observations by the reset noise, 5e-3, five times the tolerance."""
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    done = subprocess.run([sys.executable, "-c", PPO_ROLLOUT_SCRIPT], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["devices_True"] == 2 and out["devices_False"] == 1
    assert out["rollout_spec"] in ("P(None, 'envs')", "PartitionSpec(None, 'envs')"), out
    assert min(out["ends_per_env"]) >= 4, out  # every slot took at least 4 fresh starts: the pool was redrawn
    assert out["max_relative_difference"] <= 1e-3, out


OFF_POLICY_COLLECT_SCRIPT = textwrap.dedent("""
    import json, sys
    import jax, numpy as np
    import envs
    from susacer_jax.algos import sac, acer
    assert len(jax.devices()) == 2
    small = dict(hidden_sizes=(16,), batch_size=16, capacity_per_env=64, learning_starts=0)
    agents = {"sussac": (sac.make_sac, sac.SacConfig(hold_limit=3, **small), sac.make_hyper(
                  e0=3.0, te=1e5, actor_lr=3e-4, critic_lr=3e-4, alpha_lr=3e-4, tau=0.005, gamma=0.99,
                  reward_scale=1.0)),
              "susacer": (acer.make_acer, acer.AcerConfig(n=3, **small), acer.make_hyper(
                  e0=3.0, te=1e5, actor_lr=3e-5, critic_lr=1e-4, b=2.0, sigma0=0.3, gamma=0.99, bound_penalty=0.1)),
              # per-environment p, [4] given for all and taken by rows; the bandit moves slots at episode starts
              "bandit": (acer.make_acer, acer.AcerConfig(n=3, schedule="bandit", arms=(1.0, 3.0), bandit_window=4,
                                                         **small), acer.make_hyper(
                  e0=3.0, te=1e5, actor_lr=3e-5, critic_lr=1e-4, b=2.0, sigma0=0.3, gamma=0.99, bound_penalty=0.1))}
    out = {}
    for name in sys.argv[1:]:
        make, config, hyper = agents[name]
        results = {}
        for spread in (True, False):
            env = envs.make("hopper", "generalized", num_envs=4, episode_length=7, spread=spread)
            agent = make(env, config)
            state = jax.jit(agent.init)(jax.random.PRNGKey(0), hyper)
            state, info = jax.jit(lambda s: jax.lax.scan(lambda s, _: agent.collect_step(s), s, None, length=30))(state)
            results[spread] = (state.replay.data, state.env_state.obs, state.sustain, state.episode_return, info,
                               getattr(state, "bandit", None))
            out[f"{name}_devices_{spread}"] = env.devices
            if spread:
                out[f"{name}_buffer_spec"] = str(state.replay.data.obs.sharding.spec)
        split, whole = results[True], results[False]
        data = whole[0]
        out[f"{name}_ends_per_env"] = np.asarray(data.terminated | data.truncated)[:30].sum(axis=0).tolist()
        out[f"{name}_held_fraction"] = float(1 - np.asarray(data.new)[:30].mean())
        out[f"{name}_max_relative_difference"] = max(
            float(np.max(np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64)) / np.maximum(1.0, np.abs(b))))
            for a, b in zip(jax.tree.leaves(split), jax.tree.leaves(whole)))
    print(json.dumps(out))
""")


@pytest.mark.parametrize("agents", [("sussac", "susacer"), pytest.param(("bandit",), marks=pytest.mark.slow)])
def test_off_policy_collection_per_device_equals_the_one_device_collection(agents):
    """Two forced CPU devices, hopper, 4 envs, 30 collection steps of SusSAC, of SusACER (E_0 3, so about half
    the steps hold the previous action) and (slow suite) of SusACER with a bandit over E 1 and 3 (a p per
    environment, given for all four and taken by rows; about a third of the steps held) with episodes of at most
    7 steps: each device acts for and steps its own two environments (``off_policy.collect_step`` under
    ``sharding.per_device``), the buffer stays split by environment, and the buffer, observations, sustain state,
    episode returns and per-step counts equal those of one device: each device takes its rows of the noise and of
    the sustain keys drawn for all four environments.

    Tolerance: as the PPO rollout's above (1e-4 relative; 1.9e-6 measured). A device taking another device's rows
    of the noise and keys gave 5.0 (SusSAC) and 31 (SusACER)."""
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    done = subprocess.run([sys.executable, "-c", OFF_POLICY_COLLECT_SCRIPT, *agents], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    for name in agents:
        assert out[f"{name}_devices_True"] == 2 and out[f"{name}_devices_False"] == 1
        assert out[f"{name}_buffer_spec"] in ("P(None, 'envs')", "PartitionSpec(None, 'envs')"), out
        assert min(out[f"{name}_ends_per_env"]) >= 4, out  # fresh starts from the pool on both layouts
        assert 0.2 <= out[f"{name}_held_fraction"] <= 0.8, out  # the sustain process held actions
        assert out[f"{name}_max_relative_difference"] <= 1e-4, out
