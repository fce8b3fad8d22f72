"""SusACER/ACER with ``algo.normalize_obs``: the running statistics count every collected observation, both
networks see standardised inputs (the gradients are the plain agent's on hand-standardised observations), the
optimiser leaves the statistics alone, and a run with the option resumes to the uninterrupted run's numbers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import QUIET, TINY, compose_config
from omegaconf import OmegaConf

from susacer_jax.algos import acer
from susacer_jax.config import ConfigError
from susacer_jax.core import normalization
from susacer_jax.run import checkpoint
from susacer_jax.run import loop as train_module
from susacer_jax.run.plan import build_agent, make_env, plan_run

NORMALIZED = [*TINY, "algo.normalize_obs=true"]


def _agent(*overrides):
    cfg = compose_config(*overrides)
    plan = plan_run(cfg)
    return build_agent(plan, make_env(cfg, cfg.num_envs)), plan


def _standardise(stats, obs):
    """normalization.normalize in numpy, float64."""
    mean, var = np.asarray(stats.mean, np.float64), np.asarray(stats.var, np.float64)
    return np.clip((np.asarray(obs, np.float64) - mean) / np.sqrt(var + normalization.EPS), -normalization.CLIP,
                   normalization.CLIP)


STATS = normalization.RunningStats(jnp.array([0.5, -1.0, 2.0, 0.0]), jnp.array([4.0, 1.0, 0.25, 9.0]),
                                   jnp.float32(10.0))


def test_mean_action_standardises_with_the_actor_statistics():
    agent, plan = _agent(*NORMALIZED)
    state = agent.init(jax.random.PRNGKey(0), plan.hyper)
    assert isinstance(state.actor_params, acer.NormalizedActor)
    params = state.actor_params._replace(obs_stats=STATS)
    obs = jnp.array([[1.0, 1.0, 1.0, 1.0], [30.0, 0.0, 0.0, 0.0]])  # standardised: [.25, 2, -2, 1/3], [10 (clip) ...]
    expected = agent.actor.apply(params.net, jnp.asarray(_standardise(STATS, obs), jnp.float32))
    np.testing.assert_allclose(agent.mean_action(params, obs), expected, rtol=1e-6)


def test_without_the_option_the_actor_is_the_network_alone():
    agent, plan = _agent(*TINY)
    state = agent.init(jax.random.PRNGKey(0), plan.hyper)
    assert not isinstance(state.actor_params, acer.NormalizedActor)
    obs = jnp.ones((2, 4))
    expected = agent.actor.apply(state.actor_params, obs)
    np.testing.assert_array_equal(agent.mean_action(state.actor_params, obs), expected)


def test_statistics_count_every_collected_observation():
    agent, plan = _agent(*NORMALIZED)
    state = agent.init(jax.random.PRNGKey(1), plan.hyper)
    collect = jax.jit(lambda s: agent.collect_step(s)[0])
    seen = []
    for _ in range(7):
        seen.append(np.asarray(state.env_state.obs, np.float64))
        state = collect(state)
    seen = np.concatenate(seen)  # [7 * num_envs, obs_dim]
    # The initial statistics are a pseudo-count c of observations with mean 0 and variance 1.
    c = normalization.INITIAL_COUNT
    count = c + len(seen)
    mean = seen.sum(axis=0) / count
    var = (c * (1.0 + mean**2) + ((seen - mean) ** 2).sum(axis=0)) / count
    stats = state.actor_params.obs_stats
    np.testing.assert_allclose(stats.count, count, rtol=1e-6)
    np.testing.assert_allclose(stats.mean, mean, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(stats.var, var, rtol=1e-4, atol=1e-6)


def _filled(agent, plan, steps=60):
    state = agent.init(jax.random.PRNGKey(2), plan.hyper)
    collect = jax.jit(lambda s: agent.collect_step(s)[0])
    for _ in range(steps):
        state = collect(state)
    return state


def test_gradients_are_the_plain_agents_on_standardised_observations():
    agent, plan = _agent(*NORMALIZED)
    plain, _ = _agent(*TINY)
    state = _filled(agent, plan)
    state = state._replace(actor_params=state.actor_params._replace(obs_stats=STATS))
    batch = agent.sample_minibatch(state.replay, jax.random.PRNGKey(3), 16)
    actor_grads, critic_grads, metrics = jax.jit(agent.gradients)(state, batch)

    standardised = batch._replace(data=batch.data._replace(
        obs=jnp.asarray(_standardise(STATS, batch.data.obs), jnp.float32),
        next_obs=jnp.asarray(_standardise(STATS, batch.data.next_obs), jnp.float32)))
    plain_state = state._replace(actor_params=state.actor_params.net)
    plain_actor, plain_critic, plain_metrics = jax.jit(plain.gradients)(plain_state, standardised)
    for ours, theirs in zip(jax.tree.leaves((actor_grads, critic_grads)), jax.tree.leaves((plain_actor, plain_critic)),
                            strict=True):
        np.testing.assert_allclose(ours, theirs, rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(metrics["critic_loss"], plain_metrics["critic_loss"], rtol=1e-5)
    assert float(jnp.max(jnp.abs(jax.tree.leaves(actor_grads)[0]))) > 0  # a test that cannot pass on zeros


def test_an_update_trains_the_networks_and_leaves_the_statistics():
    agent, plan = _agent(*NORMALIZED)
    state = _filled(agent, plan)
    updated, _ = jax.jit(agent.update)(state)
    for before, after in zip(jax.tree.leaves(state.actor_params.obs_stats),
                             jax.tree.leaves(updated.actor_params.obs_stats), strict=True):
        np.testing.assert_array_equal(before, after)
    changed = [not np.array_equal(b, a) for b, a in zip(jax.tree.leaves(state.actor_params.net),
                                                         jax.tree.leaves(updated.actor_params.net), strict=True)]
    assert all(changed)


def test_a_bad_value_names_the_field_and_an_older_config_runs_without_it():
    with pytest.raises(ConfigError, match=r"^algo.normalize_obs='maybe' must be true or false$"):
        plan_run(compose_config(*TINY, "algo.normalize_obs=maybe"))
    cfg = compose_config(*TINY)
    OmegaConf.set_struct(cfg, False)
    del cfg.algo["normalize_obs"]  # a run folder's config.yaml from before the option
    assert plan_run(cfg).algo.normalize_obs is False


def test_a_normalised_run_resumes_to_the_uninterrupted_runs_evaluations(tmp_path):
    reference = tmp_path / "reference"
    train_module.train(compose_config(*NORMALIZED), reference, log=QUIET)
    run_dir = tmp_path / "run"
    train_module.train(compose_config(*NORMALIZED, "total_timesteps=800"), run_dir, log=QUIET)
    task = [f"resume={run_dir}", "total_timesteps=1200"]
    cfg = checkpoint.resume_config(run_dir, task, compose_config(*NORMALIZED, *task))
    train_module.train(cfg, run_dir, log=QUIET)
    assert (run_dir / "evaluations.csv").read_text() == (reference / "evaluations.csv").read_text()
    # The statistics moved away from their start: the evaluation policy saw standardised inputs.
    restored = checkpoint.validate(checkpoint.step_path(run_dir, 1200))
    like = jax.eval_shape(_agent(*NORMALIZED)[0].init, jax.random.PRNGKey(0), plan_run(cfg).hyper).actor_params
    stats = checkpoint.restore_actor(restored, like).obs_stats
    assert float(stats.count) > 1000 and not np.allclose(stats.mean, 0.0)
