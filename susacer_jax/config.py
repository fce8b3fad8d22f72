"""Checking config fields: ``ConfigError`` and the checkers every algorithm's planner uses.

Each algorithm checks its own fields with these (``susacer_jax.algos``); the generic ones (algo.name, num_envs,
total_timesteps, seed, eval) are checked by ``susacer_jax.run.plan.plan_run``. Every check fails with one line that
names the field and what is allowed.
"""

import math
from collections.abc import Collection
from typing import Any, NamedTuple

import numpy as np


class ConfigError(ValueError):
    """A config field has a value the trainer cannot run with; the message is one line naming the field."""


def value_at(cfg: Any, path: str) -> Any:
    """The config value at a dotted path; ConfigError if it is missing."""
    node = cfg
    for part in path.split("."):
        if part not in node:
            raise ConfigError(f"{path} is missing from the config")
        node = node[part]
    return node


def number(cfg, path, *, integer=False, low=None, low_open=False, high=None, missing=None) -> float:
    """The number at ``path``, checked: an integer if asked, finite, >= low (> low if low_open), <= high;
    ``missing`` (if given) where the config lacks it (see ``_setting``)."""
    value, found = _setting(cfg, path, missing)
    if not found:
        return value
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


def cycle_shape(updates_per_step: float, num_envs: int) -> tuple[int, int]:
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


def first_learning_cycle(learning_starts: int, steps_per_cycle: int) -> int:
    """The first cycle (counted from 1) that learns: the first to end with at least ``learning_starts`` env steps
    stored (``off_policy.cycle``)."""
    return max(math.ceil(learning_starts / steps_per_cycle), 1)


def updates_done(env_steps, num_envs: int, updates_per_step: float, learning_starts: int) -> np.ndarray:
    """Gradient steps done by the end of the cycle that ends at each of ``env_steps`` (env steps over all envs,
    [T]), as the off-policy loop counts them: whole cycles of ``cycle_shape``'s updates, from the first cycle
    that ends with at least ``learning_starts`` steps stored. Returns [T] int64."""
    updates_per_cycle, vector_steps_per_cycle = cycle_shape(updates_per_step, num_envs)
    steps_per_cycle = num_envs * vector_steps_per_cycle
    cycles = np.asarray(env_steps, np.int64) // steps_per_cycle
    return np.maximum(cycles - first_learning_cycle(learning_starts, steps_per_cycle) + 1, 0) * updates_per_cycle


class ReplayPlan(NamedTuple):
    """The replay and update cadence of an off-policy algorithm (ACER, SAC), checked."""

    batch_size: int
    capacity_per_env: int
    learning_starts: int
    updates_per_cycle: int
    vector_steps_per_cycle: int


def plan_replay(cfg: Any, num_envs: int, window: int, window_field: str = "algo.n") -> ReplayPlan:
    """Check algo.batch_size, buffer_size, learning_starts and updates_per_step for a replay sampled in windows of
    ``window`` steps per environment (ACER: n; SAC: 1); ``window_field`` names the field that sets it."""
    batch_size = number(cfg, "algo.batch_size", integer=True, low=1)
    buffer_size = number(cfg, "algo.buffer_size", integer=True, low=1)
    learning_starts = number(cfg, "algo.learning_starts", integer=True, low=0)
    updates_per_step = number(cfg, "algo.updates_per_step", low=0, low_open=True)
    capacity_per_env = buffer_size // num_envs
    if capacity_per_env < 1:
        raise ConfigError(f"algo.buffer_size={buffer_size} must be at least num_envs={num_envs}")
    if window > capacity_per_env:
        raise ConfigError(
            f"{window_field}={window} is larger than the per-environment capacity algo.buffer_size // num_envs = "
            f"{capacity_per_env}"
        )
    updates_per_cycle, vector_steps_per_cycle = cycle_shape(updates_per_step, num_envs)
    steps_per_cycle = num_envs * vector_steps_per_cycle
    # Learning starts at the first cycle that ends with at least learning_starts steps stored.
    rows_at_start = min(first_learning_cycle(learning_starts, steps_per_cycle) * vector_steps_per_cycle,
                        capacity_per_env)
    if rows_at_start < window:
        raise ConfigError(
            f"algo.learning_starts={learning_starts} must leave at least {window_field}={window} steps per "
            f"environment stored before learning (>= {window * num_envs} with num_envs={num_envs})"
        )
    if batch_size > rows_at_start * num_envs:
        raise ConfigError(
            f"algo.batch_size={batch_size} is larger than the {rows_at_start * num_envs} steps the buffer holds "
            f"when learning starts (raise algo.learning_starts or lower algo.batch_size)"
        )
    return ReplayPlan(batch_size, capacity_per_env, learning_starts, updates_per_cycle, vector_steps_per_cycle)


def _setting(cfg: Any, path: str, missing: Any = None) -> tuple[Any, bool]:
    """(the value at ``path``, True), or (``missing``, False) where the config lacks it and ``missing`` is given: a
    config from before the setting existed (a resumed run's config.yaml). ConfigError if it lacks it otherwise."""
    try:
        return value_at(cfg, path), True
    except ConfigError:
        if missing is None:
            raise
        return missing, False


def flag(cfg: Any, path: str, missing: bool | None = None) -> bool:
    """The true/false setting at ``path``, checked; ``missing`` (if given) where the config lacks it."""
    value, found = _setting(cfg, path, missing)
    if found and not isinstance(value, bool):
        raise ConfigError(f"{path}={value!r} must be true or false")
    return value


def choice(cfg: Any, path: str, allowed: Collection[str], missing: str | None = None) -> str:
    """The setting at ``path``, one of ``allowed``; ``missing`` (if given) where the config lacks it."""
    value, found = _setting(cfg, path, missing)
    if found and value not in allowed:
        raise ConfigError(f"{path}={value!r} is not one of: {', '.join(allowed)}")
    return value


def plan_networks(cfg: Any) -> tuple[tuple[int, ...], str]:
    """(hidden_sizes, activation) from algo.hidden_sizes and algo.activation, checked."""
    from susacer_jax.core.networks import ACTIVATIONS

    hidden_sizes = tuple(value_at(cfg, "algo.hidden_sizes"))
    if not hidden_sizes or not all(isinstance(h, int) and h > 0 for h in hidden_sizes):
        raise ConfigError(f"algo.hidden_sizes={list(hidden_sizes)} must be a non-empty list of positive integers")
    return hidden_sizes, choice(cfg, "algo.activation", ACTIVATIONS)


LR_SCHEDULES = ("constant", "linear")


def plan_lr_decay(cfg: Any, cycle_env_steps: int) -> int:
    """R of ``algo.lr_schedule=linear`` (``algos.common.linear_decay``): the cycles of ``cycle_env_steps`` env steps
    in ``total_timesteps``, rounded up; 0 for a constant step size (also for a run folder from before the option
    existed)."""
    if choice(cfg, "algo.lr_schedule", LR_SCHEDULES, missing="constant") == "constant":
        return 0
    return math.ceil(number(cfg, "total_timesteps", integer=True, low=1) / cycle_env_steps)


def plan_schedule(cfg: Any, plain: bool) -> tuple[float, float]:
    """(E_0, T_E) of the sustain schedule; ``plain`` algorithms (acer, sac) choose a new action every step."""
    e0 = number(cfg, "algo.e0", low=1)
    te = number(cfg, "algo.te", low=0)
    if plain and e0 != 1:
        name = value_at(cfg, "algo.name")
        raise ConfigError(f"algo.e0={e0} must be 1 for algo={name} (it chooses a new action every step)")
    return e0, te
