"""The sustain process: when a behaviour policy chooses a new action and when it repeats the last one.

Two clocks (docs/algorithm.md, "Two clocks"): the environment step is the simulator's finest control step; an
*agent step* is a run of environment steps over which one action is held. Hold lengths are geometric with mean
``E_t``, capped at ``hold_limit`` (= L_max = n in the paper), and a new action is forced at the first step of every
episode.

Everything here is a pure function over arrays, so SusACER, ACER (``E_0 = 1``) and sustained-exploration SAC share
one implementation. Per-environment functions are written for one environment and ``vmap``-ed by the caller, so
every environment draws its own independent random numbers.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp


class SustainState(NamedTuple):
    """What the behaviour policy remembers between environment steps (batched: leading axis num_envs).

    previous_action: [num_envs, action_dim] the action executed at the last step.
    hold_length: [num_envs] int32, steps the previous action has been executed so far (0 before the first step).
    episode_start: [num_envs] bool, the next step is the first of an episode (a new action is forced).
    """

    previous_action: jax.Array
    hold_length: jax.Array
    episode_start: jax.Array


class SustainDecision(NamedTuple):
    """The outcome of one environment step of the sustain process, for one or many environments.

    action: [..., action_dim] the action to execute.
    new: [...] bool, a new action was chosen at this step (an agent step).
    forced: [...] bool, the new action was forced (episode start or hold limit), not drawn with probability p.
    """

    action: jax.Array
    new: jax.Array
    forced: jax.Array


def expected_hold_length(env_steps: jax.Array, e0: jax.Array, te: jax.Array) -> jax.Array:
    """Scheduled expected hold length ``E_t = E_0 + (1 - E_0) * min(t / T_E, 1)``.

    Args:
      env_steps: [] environment steps collected so far, summed over all parallel environments.
      e0: [] initial expected hold length (>= 1; 1 is plain ACER).
      te: [] environment steps over which E falls linearly to 1 (0 means E = 1 from the start).
    """
    progress = jnp.where(te > 0, jnp.minimum(env_steps / jnp.maximum(te, 1e-12), 1.0), 1.0)
    return e0 + (1.0 - e0) * progress


def new_action_probability(env_steps: jax.Array, e0: jax.Array, te: jax.Array) -> jax.Array:
    """``p_t = 1 / E_t``, the probability of choosing a new action at a step where no new action is forced."""
    return 1.0 / expected_hold_length(env_steps, e0, te)


def action_std(expected_hold: jax.Array, sigma0: jax.Array, hold_limit: int) -> jax.Array:
    """Std of the per-agent-step Gaussian, ``sigma_0 / sqrt(min(E_t, L_max))``.

    Holding an action for E steps integrates its noise E times, so the paper shrinks the action covariance by 1/E to
    keep the state-space noise constant (docs/algorithm.md, "The schedule").
    """
    return sigma0 / jnp.sqrt(jnp.minimum(expected_hold, hold_limit))


def init_sustain_state(num_envs: int, action_dim: int) -> SustainState:
    """A fresh sustain state: every environment is at the start of an episode."""
    return SustainState(
        previous_action=jnp.zeros((num_envs, action_dim), jnp.float32),
        hold_length=jnp.zeros((num_envs,), jnp.int32),
        episode_start=jnp.ones((num_envs,), bool),
    )


def decide(
    key: jax.Array,
    candidate_action: jax.Array,
    previous_action: jax.Array,
    hold_length: jax.Array,
    episode_start: jax.Array,
    p: jax.Array,
    hold_limit: int,
) -> SustainDecision:
    """One environment's choice between a new action and the held one (vmap this over environments).

    Args:
      key: PRNG key of this environment for this step.
      candidate_action: [action_dim] a fresh draw from the policy, used if a new action is chosen.
      previous_action: [action_dim] the action held so far.
      hold_length: [] int, steps the previous action has already been executed.
      episode_start: [] bool, this is the first step of an episode.
      p: [] probability of a new action when none is forced.
      hold_limit: L_max; an action held this many steps is replaced.
    """
    forced = episode_start | (hold_length >= hold_limit)
    new = forced | (jax.random.uniform(key) < p)
    action = jnp.where(new, candidate_action, previous_action)
    return SustainDecision(action=action, new=new, forced=forced)


def advance(state: SustainState, decision: SustainDecision, episode_ended: jax.Array) -> SustainState:
    """The sustain state after executing ``decision``; an ended episode forces a new action next step.

    Args:
      state: sustain state before the step, batched [num_envs, ...].
      decision: the batched decision that was executed.
      episode_ended: [num_envs] bool, the step terminated or truncated the episode.
    """
    hold_length = jnp.where(decision.new, 1, state.hold_length + 1).astype(jnp.int32)
    return SustainState(
        previous_action=decision.action,
        hold_length=hold_length,
        episode_start=episode_ended,
    )
