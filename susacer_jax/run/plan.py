"""From a composed config to what a run needs: every field checked, the algorithm's static config and swept
``Hyper``, the loop's step counts (``plan_run``), and the agent on an env (``build_agent``).

Every check runs before any environment is built or anything compiles, and fails with one line that names the
field and what is allowed (``susacer_jax.config.ConfigError``).
"""

import dataclasses
import math
from typing import Any

import envs
from susacer_jax import time_scale
from susacer_jax.algos import lookup
from susacer_jax.config import ConfigError, number, value_at


@dataclasses.dataclass(frozen=True)
class RunPlan:
    """What the trainer derives from a config: the static shapes, the swept numbers and the loop's step counts."""

    algo_name: str  # its key in susacer_jax.algos.REGISTRY
    algo: Any  # the algorithm's static config (has vector_steps_per_cycle and updates_per_cycle)
    hyper: Any  # the algorithm's Hyper: float32 arrays a sweep varies
    steps_per_chunk: int  # environment steps between evaluations, a whole number of cycles
    cycles_per_chunk: int
    num_chunks: int
    env_steps: int  # total environment steps that will run (total_timesteps rounded up to whole chunks)


def plan_run(cfg: Any) -> RunPlan:
    """Check the config and derive the run's static config, swept numbers and step counts, from the config as
    ``env.time_scale`` scales it (``susacer_jax.time_scale.scaled_config``)."""
    scaled = time_scale.scaled_config(cfg)
    try:
        return _plan(scaled)
    except ConfigError as error:
        raise time_scale.explain(error, cfg) from None


def _plan(cfg: Any) -> RunPlan:
    algorithm = lookup(value_at(cfg, "algo.name"))
    num_envs = number(cfg, "num_envs", integer=True, low=1)
    total_timesteps = number(cfg, "total_timesteps", integer=True, low=1)
    number(cfg, "seed", integer=True, low=0)
    eval_interval = number(cfg, "eval.interval", integer=True, low=1)
    number(cfg, "eval.episodes", integer=True, low=1)
    algo, hyper = algorithm.plan(cfg, num_envs)
    steps_per_cycle = num_envs * algo.vector_steps_per_cycle
    cycles_per_chunk = math.ceil(eval_interval / steps_per_cycle)
    steps_per_chunk = cycles_per_chunk * steps_per_cycle
    num_chunks = math.ceil(total_timesteps / steps_per_chunk)
    return RunPlan(
        algo_name=algorithm.name,
        algo=algo,
        hyper=hyper,
        steps_per_chunk=steps_per_chunk,
        cycles_per_chunk=cycles_per_chunk,
        num_chunks=num_chunks,
        env_steps=num_chunks * steps_per_chunk,
    )


def make_env(cfg: Any, num_envs: int, spread: bool = False) -> envs.VecEnv:
    """The env of a run's config (``env.*``), ``num_envs`` copies: training takes ``num_envs``, evaluation
    ``eval.episodes``. ``spread``: split a Brax env's physics over this process's CPU devices (envs.make)."""
    env = cfg.env
    return envs.make(env.name, env.backend, num_envs, env.episode_length, spread=spread,
                     time_scale=time_scale.time_scale_of(cfg))


def build_agent(plan: RunPlan, env: envs.VecEnv):
    """The agent of a run (its algorithm on ``env``); train, evaluate and render all build it here."""
    return lookup(plan.algo_name).make(env, plan.algo)
