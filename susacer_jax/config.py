"""From a Hydra/OmegaConf config to the static AcerConfig and the swept Hyper, checking every field first.

Every check runs before any environment is built or anything compiles, and fails with one line that names the
field and what is allowed (``ConfigError``).
"""

import dataclasses
import math
from typing import Any

from susacer_jax.algos.acer import AcerConfig, Hyper, make_hyper

ALGOS = ("susacer", "acer", "ppo")


class ConfigError(ValueError):
    """A config field has a value the trainer cannot run with; the message is one line naming the field."""


@dataclasses.dataclass(frozen=True)
class RunPlan:
    """What the trainer derives from a config: the static shapes, the swept numbers and the loop's step counts."""

    algo: Any  # the algorithm's static config (AcerConfig, PpoConfig): vector_steps_per_cycle, updates_per_cycle
    hyper: Any  # the algorithm's Hyper (swept numbers)
    steps_per_chunk: int  # environment steps between evaluations, a whole number of cycles
    cycles_per_chunk: int
    num_chunks: int
    env_steps: int  # total environment steps that will run (total_timesteps rounded up to whole chunks)


def get_field(cfg: Any, path: str) -> Any:
    node = cfg
    for part in path.split("."):
        if part not in node:
            raise ConfigError(f"{path} is missing from the config")
        node = node[part]
    return node


def number(cfg, path, *, integer=False, low=None, low_open=False, high=None) -> float:
    value = get_field(cfg, path)
    kind = "an integer" if integer else "a number"
    if isinstance(value, bool) or not isinstance(value, int | float) or (integer and float(value) != int(value)):
        raise ConfigError(f"{path}={value!r} must be {kind}")
    if not math.isfinite(value):
        raise ConfigError(f"{path}={value!r} must be finite")
    if low is not None and (value <= low if low_open else value < low):
        raise ConfigError(f"{path}={value!r} must be {'>' if low_open else '>='} {low}")
    if high is not None and value > high:
        raise ConfigError(f"{path}={value!r} must be <= {high}")
    return int(value) if integer else float(value)


def _cycle_shape(updates_per_step: float, num_envs: int) -> tuple[int, int]:
    """(updates_per_cycle, vector_steps_per_cycle) for a replay ratio; one of them is 1."""
    per_vector_step = updates_per_step * num_envs
    if per_vector_step >= 1:
        whole = round(per_vector_step)
        if abs(whole - per_vector_step) < 1e-6 * per_vector_step:
            return whole, 1
    else:
        whole = round(1 / per_vector_step)
        if abs(whole - 1 / per_vector_step) < 1e-6 / per_vector_step:
            return 1, whole
    raise ConfigError(
        f"algo.updates_per_step={updates_per_step} times num_envs={num_envs} must be a whole number of gradient "
        f"steps per vector step, or 1 over a whole number"
    )


def check_network(cfg: Any) -> tuple[tuple[int, ...], str]:
    """(algo.hidden_sizes, algo.activation), checked."""
    hidden_sizes = tuple(get_field(cfg, "algo.hidden_sizes"))
    if not hidden_sizes or not all(isinstance(h, int) and h > 0 for h in hidden_sizes):
        raise ConfigError(f"algo.hidden_sizes={list(hidden_sizes)} must be a non-empty list of positive integers")
    activation = get_field(cfg, "algo.activation")
    from susacer_jax.networks import ACTIVATIONS

    if activation not in ACTIVATIONS:
        raise ConfigError(f"algo.activation={activation!r} is not one of: {', '.join(ACTIVATIONS)}")
    return hidden_sizes, activation


def plan_run(cfg: Any) -> RunPlan:
    """Check the config and derive the run's static config, swept numbers and step counts."""
    algo_name = get_field(cfg, "algo.name")
    if algo_name not in ALGOS:
        raise ConfigError(f"algo.name={algo_name!r} is not one of: {', '.join(ALGOS)}")
    num_envs = number(cfg, "num_envs", integer=True, low=1)
    number(cfg, "total_timesteps", integer=True, low=1)
    number(cfg, "seed", integer=True, low=0)
    number(cfg, "eval.interval", integer=True, low=1)
    number(cfg, "eval.episodes", integer=True, low=1)
    if algo_name == "ppo":
        from susacer_jax.algos.ppo import plan_ppo

        algo, hyper = plan_ppo(cfg, num_envs)
    else:
        algo, hyper = _plan_acer(cfg, num_envs)
    return _plan_chunks(cfg, algo, hyper, num_envs)


def _plan_acer(cfg: Any, num_envs: int) -> tuple[AcerConfig, Hyper]:
    algo_name = get_field(cfg, "algo.name")
    n = number(cfg, "algo.n", integer=True, low=1)
    batch_size = number(cfg, "algo.batch_size", integer=True, low=1)
    buffer_size = number(cfg, "algo.buffer_size", integer=True, low=1)
    learning_starts = number(cfg, "algo.learning_starts", integer=True, low=0)
    updates_per_step = number(cfg, "algo.updates_per_step", low=0, low_open=True)
    hidden_sizes, activation = check_network(cfg)

    capacity_per_env = buffer_size // num_envs
    if capacity_per_env < 1:
        raise ConfigError(f"algo.buffer_size={buffer_size} must be at least num_envs={num_envs}")
    if n > capacity_per_env:
        raise ConfigError(
            f"algo.n={n} is larger than the per-environment capacity algo.buffer_size // num_envs = {capacity_per_env}"
        )
    updates_per_cycle, vector_steps_per_cycle = _cycle_shape(updates_per_step, num_envs)
    steps_per_cycle = num_envs * vector_steps_per_cycle
    # Learning starts at the first cycle that ends with at least learning_starts steps stored.
    rows_at_start = min(max(math.ceil(learning_starts / steps_per_cycle), 1) * vector_steps_per_cycle,
                        capacity_per_env)
    if rows_at_start < n:
        raise ConfigError(
            f"algo.learning_starts={learning_starts} must leave at least algo.n={n} steps per environment stored "
            f"before learning (>= {n * num_envs} with num_envs={num_envs})"
        )
    if batch_size > rows_at_start * num_envs:
        raise ConfigError(
            f"algo.batch_size={batch_size} is larger than the {rows_at_start * num_envs} steps the buffer holds "
            f"when learning starts (raise algo.learning_starts or lower algo.batch_size)"
        )

    e0 = number(cfg, "algo.e0", low=1)
    if algo_name == "acer" and e0 != 1:
        raise ConfigError(f"algo.e0={e0} must be 1 for algo=acer (ACER chooses a new action every step)")
    hyper = make_hyper(
        e0=e0,
        te=number(cfg, "algo.te", low=0),
        actor_lr=number(cfg, "algo.actor_lr", low=0, low_open=True),
        critic_lr=number(cfg, "algo.critic_lr", low=0, low_open=True),
        b=number(cfg, "algo.b", low=0, low_open=True),
        sigma0=number(cfg, "algo.sigma0", low=0, low_open=True),
        gamma=number(cfg, "algo.gamma", low=0, low_open=True, high=1),
        bound_penalty=number(cfg, "algo.bound_penalty", low=0),
    )
    algo = AcerConfig(
        n=n,
        batch_size=batch_size,
        hidden_sizes=hidden_sizes,
        activation=activation,
        capacity_per_env=capacity_per_env,
        learning_starts=learning_starts,
        updates_per_cycle=updates_per_cycle,
        vector_steps_per_cycle=vector_steps_per_cycle,
        adam_eps=number(cfg, "algo.adam_eps", low=0, low_open=True),
        scale_std=bool(get_field(cfg, "algo.scale_std")),
    )
    return algo, hyper


def _plan_chunks(cfg: Any, algo: Any, hyper: Any, num_envs: int) -> RunPlan:
    """Chunk rounding: an evaluation interval holds a whole number of cycles (for PPO: of rollouts)."""
    steps_per_cycle = num_envs * algo.vector_steps_per_cycle
    cycles_per_chunk = math.ceil(get_field(cfg, "eval.interval") / steps_per_cycle)
    steps_per_chunk = cycles_per_chunk * steps_per_cycle
    num_chunks = math.ceil(get_field(cfg, "total_timesteps") / steps_per_chunk)
    return RunPlan(
        algo=algo,
        hyper=hyper,
        steps_per_chunk=steps_per_chunk,
        cycles_per_chunk=cycles_per_chunk,
        num_chunks=num_chunks,
        env_steps=num_chunks * steps_per_chunk,
    )
