"""The algorithm registry: ``algo.name`` -> how to plan it from a config and how to build it.

Every registered algorithm follows one contract, which is all that ``train``, ``sweep`` and the evaluator use:

- ``plan(cfg, num_envs) -> (static_config, hyper)``: checks the algorithm's own config fields (one-line
  ``ConfigError``s, nothing built); ``static_config`` is a frozen dataclass with ``vector_steps_per_cycle`` and
  ``updates_per_cycle`` (one cycle = that many vector steps, then that many gradient steps); ``hyper`` is a
  NamedTuple of float32 arrays, the numbers a sweep may vary (with the seed).
- ``make(env, static_config) -> agent`` with ``agent.init(key, hyper) -> state``,
  ``agent.train_chunk(state, num_cycles) -> (state, metrics)``, ``agent.mean_action(actor_params, obs)`` and
  ``agent.begin_episodes(state, key) -> state`` (fresh episodes on every training environment; the loop calls it
  at evaluation boundaries of runs on host simulators).
- ``state`` is a NamedTuple with (at least) ``actor_params``, ``env_steps``, ``updates``, ``key``, ``hyper``;
  ``metrics`` contains ``finished_return_sum``, ``finished_episodes`` and ``params_finite`` (and
  ``expected_hold`` if the algorithm has a sustain schedule).

To add an algorithm: write its module under ``susacer_jax/algos/`` and add one ``register`` line below.
"""

from collections.abc import Callable
from typing import Any, NamedTuple

from susacer_jax.algos import acer, acerac, ppo, sac
from susacer_jax.config import ConfigError


class Algorithm(NamedTuple):
    name: str
    plan: Callable[[Any, int], tuple[Any, Any]]  # (cfg, num_envs) -> (static config, Hyper)
    make: Callable[[Any, Any], Any]  # (VecEnv, static config) -> agent
    hyper_type: type  # the Hyper NamedTuple: its fields are the swept algo.<field> keys


REGISTRY: dict[str, Algorithm] = {}


def register(name: str, plan: Callable, make: Callable, hyper_type: type) -> None:
    REGISTRY[name] = Algorithm(name, plan, make, hyper_type)


def lookup(name: Any) -> Algorithm:
    """The registered algorithm called ``name``; ConfigError naming algo.name and every registered name."""
    if not isinstance(name, str) or name not in REGISTRY:
        raise ConfigError(f"algo.name={name!r} is not one of: {', '.join(REGISTRY)}")
    return REGISTRY[name]


def swept_keys(name: str) -> tuple[str, ...]:
    """Config keys that may differ inside one compiled program: the seed and ``algo.<field>`` per Hyper field."""
    return ("seed", *(f"algo.{field}" for field in lookup(name).hyper_type._fields))


register("susacer", acer.plan_acer, acer.make_acer, acer.Hyper)
register("acer", acer.plan_acer, acer.make_acer, acer.Hyper)
register("sussac", sac.plan_sac, sac.make_sac, sac.Hyper)
register("sac", sac.plan_sac, sac.make_sac, sac.Hyper)
register("ppo", ppo.plan_ppo, ppo.make_ppo, ppo.Hyper)
register("acerac", acerac.plan_acerac, acerac.make_acerac, acerac.Hyper)
