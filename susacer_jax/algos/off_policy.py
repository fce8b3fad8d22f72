"""What the off-policy algorithms (SusACER/ACER and SusSAC/SAC) share: collecting a vector step with the sustain
process, the cycle of collection and gradient steps, the jitted chunk of cycles, and Adam with a swept step size.

Each function works on the algorithm's own TrainState (a NamedTuple) through the fields every off-policy state has:
``replay``, ``env_state``, ``sustain``, ``episode_return``, ``env_steps``, ``updates``, ``key``.
"""

import functools
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

from envs import VecEnv
from susacer_jax.algos import parallel
from susacer_jax.algos.common import adam_step, all_finite, track_episodes  # noqa: F401  (used as off_policy.*)
from susacer_jax.core import replay, sustain

# policy(inputs, obs [n, obs_dim], noise [n, action_dim]) -> (candidate [n, action_dim], log_prob(action) -> [n]):
# a draw from the behaviour policy made from standard-normal noise, and the behaviour log-density of whichever
# action is executed. inputs: the pytree the policy reads (its parameters, the schedule's std), passed in rather
# than closed over because the policy runs inside each device's program on a split env (parallel.on_env_shares).
Policy = Callable[[Any, jax.Array, jax.Array], tuple[jax.Array, Callable[[jax.Array], jax.Array]]]


def empty_replay(env: VecEnv, env_state, capacity_per_env: int) -> replay.ReplayState:
    """An empty replay buffer ([capacity_per_env, num_envs, ...] leaves) shaped after ``env``'s transitions."""
    num_envs, action_dim = env.num_envs, env.action_size
    example = replay.Transition(
        obs=env_state.obs,
        action=jnp.zeros((num_envs, action_dim)),
        reward=jnp.zeros((num_envs,)),
        terminated=jnp.zeros((num_envs,), bool),
        truncated=jnp.zeros((num_envs,), bool),
        next_obs=env_state.obs,
        new=jnp.zeros((num_envs,), bool),
        forced=jnp.zeros((num_envs,), bool),
        log_prob=jnp.zeros((num_envs,)),
        p=jnp.zeros((num_envs,)),
    )
    return parallel.keep_split(env, replay.init_replay(capacity_per_env, example))


# Fields of an off-policy TrainState that hold one entry per environment: split over the devices with the physics,
# and never read by a gradient step except through its minibatch.
PER_ENV_FIELDS = ("replay", "env_state", "sustain", "episode_return")


def minibatch_gradients(env: VecEnv, state, batch_size: int, sample: Callable, gradients: Callable,
                        sample_key: jax.Array, gradient_key: jax.Array) -> Any:
    """``gradients(learner, batch, gradient_key)`` on a minibatch ``sample(state.replay, sample_key, batch_size)``:
    a pytree of means over the minibatch (gradients, metrics); data parallel over a split env
    (``parallel.minibatch_gradients``).

    learner: ``state`` without its per-environment fields (``PER_ENV_FIELDS`` set to None): parameters, optimiser
    states, counters, hyperparameters.
    """
    learner = state._replace(**{field: None for field in PER_ENV_FIELDS})
    return parallel.minibatch_gradients(env, state.replay, learner, batch_size, sample, gradients, sample_key,
                                        gradient_key)


def act_and_step(env: VecEnv, per_env: tuple, shared: tuple, rows: Callable, policy: Policy,
                 hold_limit: int) -> tuple[tuple, tuple, dict]:
    """One vector step of ``env``'s n environments: the behaviour policy's candidate, the sustain decision, the env
    step, the transition to store and the episode returns.

    per_env: (env_state, sustain_state, episode_return [n]); shared: (policy_inputs, noise [N, action_dim] standard
    normal, sustain_keys [N] keys, p: [] one new-action probability for all, or [N] one per environment
    (``core/hold_schedules.py``)), the noise, keys and a [N] p given for all N environments; ``rows`` takes this
    call's n of them (``parallel.on_env_shares``). Returns ((env_state, sustain_state, episode_return, transition
    [n, ...]), (), totals: finished-episode return sum and count, new actions).
    """
    env_state, sustain_state, episode_return = per_env
    policy_inputs, noise, sustain_keys, p = shared
    obs = env_state.obs
    candidate, log_prob = policy(policy_inputs, obs, rows(noise))
    per_env_p = jnp.ndim(p) == 1
    p = rows(p) if per_env_p else p
    decision = jax.vmap(sustain.decide, in_axes=(0, 0, 0, 0, 0, 0 if per_env_p else None, None))(
        rows(sustain_keys),
        candidate,
        sustain_state.previous_action,
        sustain_state.hold_length,
        sustain_state.episode_start,
        p,
        hold_limit,
    )
    env_state, result = env.step(env_state, decision.action)
    ended = result.terminated | result.truncated
    transition = replay.Transition(
        obs=obs,
        action=decision.action,
        reward=result.reward,
        terminated=result.terminated,
        truncated=result.truncated,
        next_obs=result.final_obs,
        new=decision.new,
        forced=decision.forced,
        log_prob=log_prob(decision.action),
        p=jnp.broadcast_to(p, result.reward.shape),
    )
    episode_return, finished_sum, finished = track_episodes(episode_return, result.reward, ended)
    per_env = (env_state, sustain.advance(sustain_state, decision, ended), episode_return, transition)
    totals = {"finished_return_sum": finished_sum, "finished_episodes": finished, "new_actions": jnp.sum(decision.new)}
    return per_env, (), totals


def collect_step(env: VecEnv, state, policy: Policy, policy_inputs: Any, p: jax.Array,
                 hold_limit: int, noise: jax.Array | None = None) -> tuple[Any, dict]:
    """One vector step (``act_and_step``), its transitions added to the replay buffer: keep the held action with
    probability 1 - p; new at episode starts and after ``hold_limit`` steps. With p = 1 every step takes the
    candidate: the plain algorithm (ACER, SAC). p: [] for every environment, or [num_envs] one each.

    info: the step's finished-episode return sum and count and new-action fraction (summed over a cycle by
    ``cycle``), and per environment ``ended`` [num_envs] bool and ``finished_return`` [num_envs] (the return of the
    episode the step ended, 0 elsewhere), for a schedule that learns from episodes (``hold_schedules``).

    noise: the [num_envs, action_dim] noise the policy turns into candidates, drawn by the algorithm's own
    exploration process (coloured, autocorrelated); None: white, standard normal, drawn here. The noise and the
    sustain keys are drawn for all environments, so that each device of a split env takes its rows of the same
    numbers (``parallel.on_env_shares``).
    """
    key, noise_key, sustain_key = jax.random.split(state.key, 3)
    if noise is None:
        noise = jax.random.normal(noise_key, (env.num_envs, env.action_size))
    sustain_keys = jax.random.split(sustain_key, env.num_envs)
    act = functools.partial(act_and_step, policy=policy, hold_limit=hold_limit)
    (env_state, sustain_state, episode_return, transition), _, totals = parallel.on_env_shares(
        act, env, (state.env_state, state.sustain, state.episode_return), (policy_inputs, noise, sustain_keys, p)
    )
    ended = transition.terminated | transition.truncated
    info = {
        "finished_return_sum": totals["finished_return_sum"],
        "finished_episodes": totals["finished_episodes"],
        "new_action_fraction": totals["new_actions"] / env.num_envs,
        "ended": ended,
        "finished_return": jnp.where(ended, state.episode_return + transition.reward, 0.0),
    }
    state = state._replace(
        replay=parallel.keep_split(env, replay.add(state.replay, transition)),
        env_state=env_state,
        sustain=sustain_state,
        episode_return=episode_return,
        env_steps=state.env_steps + env.num_envs,
        key=key,
    )
    return state, info


def begin_episodes(env: VecEnv, state, key: jax.Array):
    """Fresh episodes on every training environment, from ``env.reset(key)``, with the sustain process and the
    running returns started again and each environment's newest stored step closed (``replay.close_rows``).

    The training loop calls this at every evaluation boundary of a run on a host simulator, whose state lives
    outside the train state and cannot be checkpointed: a resumed run then continues exactly as the uninterrupted
    one does (docs/algorithm.md, "Runs on host simulators")."""
    return state._replace(
        replay=parallel.keep_split(env, replay.close_rows(state.replay)),
        env_state=env.reset(key),
        sustain=sustain.init_sustain_state(env.num_envs, env.action_size),
        episode_return=jnp.zeros_like(state.episode_return),
    )


def cycle(state, collect: Callable, update: Callable, config) -> tuple[Any, dict]:
    """``config.vector_steps_per_cycle`` collection steps, then (once ``config.learning_starts`` environment steps
    are stored) ``config.updates_per_cycle`` gradient steps; update metrics are averaged over the cycle."""
    state, collect_info = jax.lax.scan(lambda s, _: collect(s), state, None, length=config.vector_steps_per_cycle)
    learning = state.env_steps >= config.learning_starts

    def learn(s):
        s, metrics = jax.lax.scan(lambda s, _: update(s), s, None, length=config.updates_per_cycle)
        return s, jax.tree.map(jnp.mean, metrics)

    def skip(s):
        return s, jax.tree.map(jnp.zeros_like, jax.eval_shape(learn, s)[1])

    state, update_metrics = jax.lax.cond(learning, learn, skip, state)
    info = {
        "finished_return_sum": jnp.sum(collect_info["finished_return_sum"]),
        "finished_episodes": jnp.sum(collect_info["finished_episodes"]),
        "new_action_fraction": jnp.mean(collect_info["new_action_fraction"]),
        "learned": learning.astype(jnp.float32),
        **update_metrics,
    }
    return state, info


def train_chunk(state, num_cycles: int, collect: Callable, update: Callable, config) -> tuple[Any, dict]:
    """``num_cycles`` cycles as one scan; per-chunk metrics: finished episodes and their return summed, update
    metrics averaged over the cycles that learned, the new-action fraction averaged over all steps."""
    state, info = jax.lax.scan(lambda s, _: cycle(s, collect, update, config), state, None, length=num_cycles)
    learned = info.pop("learned")
    summed = {k: jnp.sum(info.pop(k)) for k in ("finished_return_sum", "finished_episodes")}
    new_fraction = jnp.mean(info.pop("new_action_fraction"))
    denominator = jnp.maximum(jnp.sum(learned), 1.0)
    averaged = {k: jnp.sum(v * learned) / denominator for k, v in info.items()}
    # Env steps per agent step: the mean realised hold length of the chunk.
    mean_hold = 1.0 / jnp.maximum(new_fraction, 1e-12)
    return state, {**summed, **averaged, "new_action_fraction": new_fraction, "mean_hold_length": mean_hold}

