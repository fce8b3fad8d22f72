"""Which expected hold length each environment acts with: one schedule for all, a fixed population, or a bandit.

SusACER's behaviour policy holds an action for a geometric number of steps with mean E (``core/sustain.py``). The
paper gives every environment the same E_t, falling linearly from E_0 to 1 over T_E (``schedule=linear``). A vector
of environments can do more (docs/algorithm.md, "Schedules that choose themselves"):

- ``population``: environment i acts with arm ``i mod K`` of a set of expected hold lengths (``algo.arms``, e.g.
  1, 2, 4, 8), each of which may fall to 1 over ``arms_te`` as the linear schedule does;
- ``bandit``: a sliding-window Thompson sampler moves environment slots between the arms at episode starts, on a
  signal of how much return each arm's behaviour episodes collect against the other arms' at the same moment.

The importance weights already take a per-step p (``losses.log_importance_ratios`` divides the target's p by the p
each step was collected with), so a mixture of time scales needs no new correction. The target policy, whose value
the critic learns and whose p and action std the weights use, is the linear schedule's (``algo.e0``, ``algo.te``)
under every schedule; every arm acts with the target's action std, so that an arm differs from the target only in
when it holds (a per-arm std would put a factor (std_arm / std)^A into the first step's weight, 0.004 on ant's 8
action dimensions for E = 4 against E = 1).

A schedule also needs a clock: ``total`` counts env steps over all environments (the setting's original meaning),
``per_env`` env steps of one environment, ``updates`` gradient steps.

Everything is a pure function over arrays; the bandit's state is a small pytree beside the train state.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

SCHEDULES = ("linear", "population", "bandit")
CLOCKS = ("total", "per_env", "updates")


def clock_time(clock: str, env_steps: jax.Array, updates: jax.Array, num_envs: int) -> jax.Array:
    """The schedule's time t: env steps over all ``num_envs`` environments (``total``), env steps of one
    environment (``per_env``), or gradient steps (``updates``). env_steps, updates: [] int32 counters."""
    if clock == "total":
        return env_steps
    if clock == "per_env":
        return env_steps / num_envs
    if clock == "updates":
        return updates
    raise ValueError(f"algo.schedule_clock={clock!r} must be one of {', '.join(CLOCKS)}")


def arm_holds(arms: jax.Array, t: jax.Array, arms_te: float) -> jax.Array:
    """Each arm's expected hold length at time t: ``E_k + (1 - E_k) * min(t / arms_te, 1)``; constant E_k when
    ``arms_te`` is 0 (the arms never decay).

    Args: arms: [K] initial expected hold lengths (>= 1); t: [] the clock's time; arms_te: static, >= 0.
    Returns: [K].
    """
    if not arms_te:
        return arms
    progress = jnp.minimum(t / arms_te, 1.0)
    return arms + (1.0 - arms) * progress


def population_arms(num_envs: int, num_arms: int) -> jax.Array:
    """The fixed population's arm of each environment, ``i mod K``: [num_envs] int32 (shares differ by at most 1)."""
    return jnp.arange(num_envs, dtype=jnp.int32) % num_arms


def shares(arm: jax.Array, num_arms: int) -> jax.Array:
    """How many environments act with each arm: [K] int32, summing to num_envs. arm: [num_envs] int32."""
    return jnp.sum(arm[:, None] == jnp.arange(num_arms)[None, :], axis=0, dtype=jnp.int32)


class BanditState(NamedTuple):
    """The bandit over the arms (``bandit_record``, ``bandit_assign``).

    arm: [num_envs] int32, the arm each environment acts with in its current episode.
    signals: [K, W] float32, each arm's last W standardised episode signals (a ring; slot ``count % W`` is next).
    count: [K] int32, signals recorded for each arm so far (min(count, W) of the ring are valid).
    baseline: [] float32, running mean of finished behaviour returns over all arms.
    spread: [] float32, running mean square of their deviation from the baseline.
    episodes: [] int32, finished episodes recorded so far.
    """

    arm: jax.Array
    signals: jax.Array
    count: jax.Array
    baseline: jax.Array
    spread: jax.Array
    episodes: jax.Array


def bandit_init(num_envs: int, num_arms: int, window: int) -> BanditState:
    """A bandit with no evidence: environment slots spread over the arms as the population's are."""
    return BanditState(
        arm=population_arms(num_envs, num_arms),
        signals=jnp.zeros((num_arms, window), jnp.float32),
        count=jnp.zeros((num_arms,), jnp.int32),
        baseline=jnp.zeros((), jnp.float32),
        spread=jnp.zeros((), jnp.float32),
        episodes=jnp.zeros((), jnp.int32),
    )


def bandit_record(state: BanditState, ended: jax.Array, returns: jax.Array) -> BanditState:
    """Fold one vector step's finished episodes into the bandit.

    The signal of an episode is its behaviour return standardised by the running mean and spread of all arms'
    recent returns (updated with this step's episodes first). All arms act with the same actor at the same moment,
    so the signal compares time scales with the shared policy's progress taken out; it is not the target policy's
    return, and is not used as one. The running statistics average the first ``window * K`` episodes equally and
    then forget with rate 1 / (window * K), so they follow the policy as it learns.

    Args:
      state: the bandit before the step.
      ended: [num_envs] bool, the environment's episode ended at this step.
      returns: [num_envs] the behaviour return of each ended episode (read only where ended).
    """
    num_arms, window = state.signals.shape
    finished = jnp.sum(ended)
    any_finished = finished > 0
    mean_return = jnp.sum(jnp.where(ended, returns, 0.0)) / jnp.maximum(finished, 1)
    episodes = state.episodes + finished
    # Equal weights up to window * K episodes, then an exponential forgetting of that memory, for m at once.
    memory = window * num_arms
    rate = jnp.maximum(finished / jnp.maximum(episodes, 1), 1.0 - (1.0 - 1.0 / memory) ** finished)
    rate = jnp.where(any_finished, rate, 0.0)
    baseline = state.baseline + rate * (mean_return - state.baseline)
    square = jnp.sum(jnp.where(ended, (returns - baseline) ** 2, 0.0)) / jnp.maximum(finished, 1)
    spread = state.spread + rate * (square - state.spread)
    signal = (returns - baseline) / jnp.sqrt(spread + 1e-8)

    # Each ended episode takes the next ring slot of its arm, in environment order within one step.
    one_hot = (state.arm[:, None] == jnp.arange(num_arms)[None, :]) & ended[:, None]  # [N, K]
    rank = jnp.take_along_axis(jnp.cumsum(one_hot, axis=0), state.arm[:, None], axis=1)[:, 0] - 1
    slot = (state.count[state.arm] + rank) % window
    keep = ended & (rank < window)  # more than W episodes of one arm in one step: the first W are kept
    rows = jnp.where(keep, state.arm, num_arms)  # out of range: dropped
    signals = state.signals.at[rows, slot].set(signal, mode="drop")
    return state._replace(signals=signals, count=state.count + jnp.sum(one_hot, axis=0, dtype=jnp.int32),
                          baseline=baseline, spread=spread, episodes=episodes)


def arm_posteriors(state: BanditState) -> tuple[jax.Array, jax.Array]:
    """Each arm's posterior over its mean signal: (mean [K], std [K]).

    A Gaussian with unit noise (the signals are standardised) and a N(0, 1) prior: after n valid signals of sum S,
    the mean is S / (n + 1) and the std 1 / sqrt(n + 1)."""
    window = state.signals.shape[1]
    valid = jnp.minimum(state.count, window)
    in_window = jnp.arange(window)[None, :] < valid[:, None]
    total = jnp.sum(jnp.where(in_window, state.signals, 0.0), axis=1)
    return total / (valid + 1.0), 1.0 / jnp.sqrt(valid + 1.0)


def bandit_assign(state: BanditState, key: jax.Array, episode_start: jax.Array, floor: float) -> BanditState:
    """Give every environment that starts an episode an arm: Thompson sampling, each environment with its own
    draw (so that many slots freed at once spread over the arms in proportion to each arm's chance of being best),
    and with probability ``floor`` an arm drawn uniformly, so that no arm's evidence goes stale for good.

    Args: key: PRNG key; episode_start: [num_envs] bool; floor: static, in [0, 1].
    """
    num_envs = state.arm.shape[0]
    num_arms = state.signals.shape[0]
    mean, std = arm_posteriors(state)
    draw_key, uniform_key, pick_key = jax.random.split(key, 3)
    draws = mean[None, :] + std[None, :] * jax.random.normal(draw_key, (num_envs, num_arms))
    chosen = jnp.argmax(draws, axis=1).astype(jnp.int32)
    uniform = jax.random.uniform(uniform_key, (num_envs,)) < floor
    random_arm = jax.random.randint(pick_key, (num_envs,), 0, num_arms, jnp.int32)
    chosen = jnp.where(uniform, random_arm, chosen)
    return state._replace(arm=jnp.where(episode_start, chosen, state.arm))
