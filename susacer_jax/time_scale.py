"""Finer control: a run at ``env.time_scale=k`` trains on the same task at a k times shorter control step, with its
discounting and, by default, its algorithm's settings kept in simulated seconds (docs/algorithm.md, "Finer control").

The env side is ``envs.make(..., time_scale=k)``: the control step is dt / k, an episode lasts as many simulated
seconds (k times as many env steps) and each step earns 1/k of its reward, so returns keep their units. Here, the
config the trainer runs with at that k (``scaled_config``):

- always: the discount gamma becomes gamma^(1/k) (PPO's GAE lambda too), so the horizon in seconds is unchanged;
- ``keep_in_seconds.budget``: ``total_timesteps``, ``eval.interval``, ``algo.learning_starts`` and
  ``algo.buffer_size`` times k, so budgets and intervals count control steps of the env's own step (the same
  simulated time) and the buffer holds as many seconds of experience;
- ``keep_in_seconds.schedule``: the sustain schedule's ``algo.e0`` and ``algo.te`` (and the arms' ``algo.arms`` and
  ``algo.arms_te``) times k, so a hold lasts as long in seconds. E_0 = 1 (ACER, SAC: no sustain) stays 1: a
  baseline without sustain stays one at every k. On ``algo.schedule_clock=updates`` with
  ``keep_in_seconds.updates``, T_E counts gradient steps, whose number per second is kept, so it stays. ACERAC's
  noise autocorrelation ``algo.alpha`` becomes alpha^(1/k), so its correlation time (alpha^j falls to 1/e after
  j = -1 / ln(alpha) steps) lasts as long in seconds, as the authors' finer-control runs set it;
- ``keep_in_seconds.horizon``: ``algo.n`` (SusACER's trajectories and hold limit, ACERAC's window),
  ``algo.hold_limit`` (SusSAC) and ``algo.horizon`` (PPO's rollout) times k, so they span the same simulated time;
- ``keep_in_seconds.updates``: ``algo.updates_per_step`` over k (PPO: ``algo.minibatch_size`` times k), so a run
  makes as many gradient steps per simulated second and its update cost does not grow with k.

Every option defaults to true; k = 1 changes nothing. The run folder keeps the config as given (``env.time_scale``
and the unscaled numbers), and every reader derives the scaled one from it here, so a resumed run scales it again
in the same way.
"""

import copy
from typing import Any

from omegaconf import DictConfig, ListConfig, open_dict

from susacer_jax.config import ConfigError

KEEP = ("budget", "schedule", "horizon", "updates")
# What each option multiplies by k (divides, for "updates"): config paths, each scaled where the config has it.
SCALED: dict[str, tuple[str, ...]] = {
    "budget": ("total_timesteps", "eval.interval", "algo.learning_starts", "algo.buffer_size"),
    "schedule": ("algo.e0", "algo.te", "algo.arms", "algo.arms_te"),
    "horizon": ("algo.n", "algo.hold_limit", "algo.horizon"),
    "updates": ("algo.minibatch_size",),
}
DIVIDED = {"updates": ("algo.updates_per_step",)}
ROOTS = ("algo.gamma", "algo.gae_lambda")  # raised to the power 1/k
ROOTED = {"schedule": ("algo.alpha",)}  # raised to the power 1/k where the option is on


def time_scale_of(cfg: Any) -> int:
    """``env.time_scale`` (1 when the config has none: run folders written before it existed), checked."""
    env = cfg.get("env") or {}
    k = env.get("time_scale", 1)
    if isinstance(k, float) and k.is_integer():
        k = int(k)
    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        raise ConfigError(f"env.time_scale={k!r} must be an integer >= 1 (the control step is the env's own / k)")
    return k


def kept_in_seconds(cfg: Any) -> dict[str, bool]:
    """The ``keep_in_seconds`` options (each true when absent), checked."""
    given = cfg.get("keep_in_seconds") or {}
    unknown = sorted(set(given) - set(KEEP))
    if unknown:
        raise ConfigError(f"keep_in_seconds.{unknown[0]} is not an option; the options are: {', '.join(KEEP)}")
    kept = {key: given.get(key, True) for key in KEEP}
    for key, value in kept.items():
        if not isinstance(value, bool):
            raise ConfigError(f"keep_in_seconds.{key}={value!r} must be true or false")
    return kept


def env_steps_per_budget_step(cfg: Any) -> int:
    """How many env steps one step of ``total_timesteps`` is: k where ``keep_in_seconds.budget`` counts budgets in
    control steps of the env's own step, else 1."""
    return time_scale_of(cfg) if kept_in_seconds(cfg)["budget"] else 1


def scaled_config(cfg: DictConfig) -> DictConfig:
    """The config a run at ``env.time_scale=k`` trains with (module docstring); ``cfg`` itself when k = 1."""
    k = time_scale_of(cfg)
    kept = kept_in_seconds(cfg)
    if k == 1:
        return cfg
    scaled = copy.deepcopy(cfg)
    with open_dict(scaled):
        for path in ROOTS:
            _update(scaled, path, lambda value: float(value) ** (1.0 / k))
        for option, on in kept.items():
            if not on:
                continue
            for path in SCALED.get(option, ()):
                if path in ("algo.e0", "algo.arms"):  # E = 1 (a new action every step) stays 1
                    _update(scaled, path, lambda value: value if value == 1 else value * k)
                elif path in ("algo.te", "algo.arms_te") and _counts_kept_updates(cfg, kept):
                    continue  # gradient steps per simulated second are kept: a span of updates is already seconds
                else:
                    _update(scaled, path, lambda value: value * k)
            for path in DIVIDED.get(option, ()):
                _update(scaled, path, lambda value: value / k)
            for path in ROOTED.get(option, ()):  # a negative alpha is left for the planner to reject
                _update(scaled, path, lambda value: float(value) ** (1.0 / k) if value >= 0 else value)
    return scaled


def _counts_kept_updates(cfg: DictConfig, kept: dict[str, bool]) -> bool:
    """The schedule's clock counts gradient steps (``algo.schedule_clock=updates``), and ``keep_in_seconds.updates``
    keeps their number per simulated second."""
    algo = cfg.get("algo") or {}
    return algo.get("schedule_clock") == "updates" and kept["updates"]


def _update(cfg: DictConfig, path: str, change) -> None:
    """Replaces the number at ``path`` (where the config has one) by ``change(number)``."""
    *parents, leaf = path.split(".")
    node = cfg
    for part in parents:
        if part not in node:
            return
        node = node[part]
    value = node.get(leaf)
    if isinstance(value, ListConfig | list):  # a list of numbers (algo.arms): each number changed
        node[leaf] = [_changed(item, change) for item in value]
        return
    node[leaf] = _changed(value, change)


def _changed(value: Any, change) -> Any:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return value  # absent, null (PPO's target_kl style options) or not a number: the planner checks what it reads
    return change(value)


def explain(error: ConfigError, cfg: Any) -> ConfigError:
    """``error`` with a note of what env.time_scale changed, for a check that failed on a scaled number."""
    k = time_scale_of(cfg)
    if k == 1:
        return error
    return ConfigError(f"{error} (at env.time_scale={k}, after keep_in_seconds scaled the config: "
                       "susacer_jax/time_scale.py)")
