"""SusACER/ACER with ``algo.lr_schedule=linear``: both step sizes fall as 1 - c / C over the C cycles of
total_timesteps and stay at 1 / C past them (``common.linear_decay``, PPO's schedule), the updates really step with
them, a constant run is untouched (no extra metrics), and bad or missing values are handled."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import TINY, compose_config
from omegaconf import OmegaConf

from susacer_jax.algos.common import linear_decay
from susacer_jax.config import ConfigError
from susacer_jax.run.plan import build_agent, make_env, plan_run

# TINY: 4 envs, 1/4 updates per env step -> a cycle is one vector step (4 env steps) and one update;
# total_timesteps 1200 -> C = 300 cycles; learning starts after 200 env steps (cycle 49 is the first to learn).
CYCLES = 300


def _agent(*overrides):
    cfg = compose_config(*TINY, *overrides)
    plan = plan_run(cfg)
    return build_agent(plan, make_env(cfg, cfg.num_envs)), plan


def test_linear_decay_against_worked_numbers():
    # R = 4: cycles 0..3 step with 1, 3/4, 1/2, 1/4; later cycles keep 1/4
    got = [float(linear_decay(jnp.int32(r), 4)) for r in range(7)]
    np.testing.assert_allclose(got, [1.0, 0.75, 0.5, 0.25, 0.25, 0.25, 0.25], rtol=1e-7)
    np.testing.assert_allclose(float(linear_decay(jnp.int32(0), 1)), 1.0)


def _decay_cycles(*overrides):
    return plan_run(compose_config(*TINY, *overrides)).algo.lr_decay_cycles


def test_linear_schedule_plans_the_budgets_cycles_and_constant_plans_none():
    assert _decay_cycles("algo.lr_schedule=linear") == CYCLES
    assert _decay_cycles() == 0  # the embedded default
    # a budget that is not a whole number of cycles rounds up, like PPO's rollouts
    assert _decay_cycles("algo.lr_schedule=linear", "total_timesteps=1202") == CYCLES + 1


def test_step_sizes_follow_the_cycle_counter():
    agent, plan = _agent("algo.lr_schedule=linear")
    state = agent.init(jax.random.PRNGKey(0), plan.hyper)
    actor_lr, critic_lr = float(plan.hyper.actor_lr), float(plan.hyper.critic_lr)
    for cycle in (0, 49, 150, 299, 300, 450):
        # during cycle c's updates the counter already holds its 4 env steps: 4 (c + 1)
        at = state._replace(env_steps=jnp.int32(4 * (cycle + 1)))
        fraction = max(1 - cycle / CYCLES, 1 / CYCLES)
        got = [float(x) for x in agent.step_sizes(at)]
        np.testing.assert_allclose(got, [actor_lr * fraction, critic_lr * fraction], rtol=1e-6)
    constant, _ = _agent()
    late = state._replace(env_steps=jnp.int32(1000))
    assert [float(x) for x in constant.step_sizes(late)] == [actor_lr, critic_lr]


def test_the_update_steps_with_the_decayed_sizes_and_only_a_decaying_run_logs_them():
    linear, plan = _agent("algo.lr_schedule=linear")
    constant, _ = _agent()
    chunk = jax.jit(linear.train_chunk, static_argnums=1)
    state, _ = chunk(linear.init(jax.random.PRNGKey(0), plan.hyper), 149)  # cycles 0..148 done
    ours, metrics = chunk(state, 1)  # cycle 149: fraction 1 - 149 / 300
    fraction = 1 - 149 / CYCLES
    np.testing.assert_allclose(float(metrics["actor_lr"]), float(plan.hyper.actor_lr) * fraction, rtol=1e-6)
    np.testing.assert_allclose(float(metrics["critic_lr"]), float(plan.hyper.critic_lr) * fraction, rtol=1e-6)
    scaled = state._replace(hyper=state.hyper._replace(
        actor_lr=plan.hyper.actor_lr * fraction, critic_lr=plan.hyper.critic_lr * fraction))
    constant_chunk = jax.jit(constant.train_chunk, static_argnums=1)
    theirs, constant_metrics = constant_chunk(scaled, 1)
    for params in ("actor_params", "critic_params"):
        for a, b in zip(jax.tree.leaves(getattr(ours, params)), jax.tree.leaves(getattr(theirs, params)), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-9)
    assert "actor_lr" not in constant_metrics and "critic_lr" not in constant_metrics
    full, _ = constant_chunk(state, 1)  # the undecayed step lands elsewhere
    assert not np.allclose(jax.tree.leaves(full.actor_params)[0], jax.tree.leaves(ours.actor_params)[0])


def test_a_bad_schedule_names_the_field():
    with pytest.raises(ConfigError, match=r"^algo.lr_schedule='cosine' is not one of: constant, linear$"):
        plan_run(compose_config(*TINY, "algo.lr_schedule=cosine"))


def test_an_older_config_keeps_its_step_sizes_constant():
    cfg = compose_config(*TINY, "algo.lr_schedule=linear")
    OmegaConf.set_struct(cfg, False)
    del cfg.algo["lr_schedule"]  # a run folder's config.yaml from before the option
    assert plan_run(cfg).algo.lr_decay_cycles == 0
