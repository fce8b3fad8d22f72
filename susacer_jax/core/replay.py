"""Replay: a ring buffer of JAX arrays inside the train state, sampled as length-n trajectories.

Layout: every stored field has shape ``[capacity_per_env, num_envs, ...]``; one vector step writes one row at the
write cursor, in place (``dynamic_update_index_in_dim``), so an insert costs the size of a row, never of the buffer.
All environments are written together, so one cursor and one size serve every column.

Two samplers: :func:`sample` (SusACER) draws n-step trajectories starting at agent steps; :func:`sample_transitions`
(SAC) draws single transitions uniformly over all stored steps. Both draw positions with :func:`draw_positions`.

Why not flashbax: its trajectory buffer samples start positions uniformly over *all* stored steps and knows nothing
of episode ends, while SusACER needs starts drawn uniformly over *agent steps* (``new = 1``) and trajectories cut at
the end of their episode (docs/algorithm.md, "Replay windows"). Both are a few lines here on top of a plain ring buffer.
"""

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

# Start positions are drawn by rejection: a uniform draw over stored positions is kept if it is an agent step. With
# hold limit L_max at least one step in L_max is an agent step, so each draw is kept with probability >= 1 / L_max:
# a first round of CANDIDATES_PER_SLOT * L_max draws per slot expects >= CANDIDATES_PER_SLOT keeps per slot. The cap
# on further rounds only guards against a buffer with no agent step at all (impossible once learning starts).
CANDIDATES_PER_SLOT = 2
MAX_REJECTION_ROUNDS = 1000


class Transition(NamedTuple):
    """One environment step as stored (leading axes: [num_envs] when added, [capacity, num_envs] when stored).

    obs: [..., obs_dim] observation the action was chosen at.
    action: [..., action_dim] the executed action (unclipped Gaussian sample; the env clips).
    reward: [...] float32.
    terminated: [...] bool, the episode ended in an MDP terminal state (bootstrap with 0).
    truncated: [...] bool, the episode hit its time limit (bootstrap from next_obs).
    next_obs: [..., obs_dim] the observation reached: the true final observation at an episode end.
    new: [...] bool, a new action was chosen here (an agent step).
    forced: [...] bool, the new action was forced (episode start or hold limit).
    log_prob: [...] log-density of the action under the behaviour policy at collection time.
    p: [...] new-action probability p_t at collection time.
    """

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    next_obs: jax.Array
    new: jax.Array
    forced: jax.Array
    log_prob: jax.Array
    p: jax.Array


class ReplayState(NamedTuple):
    """data: Transition with leaves [capacity_per_env, num_envs, ...]; cursor: [] next row to write; size: [] rows."""

    data: Transition
    cursor: jax.Array
    size: jax.Array


class Trajectories(NamedTuple):
    """A minibatch of trajectories: data leaves [batch, n, ...]; length: [batch] valid steps L (1 <= L <= n)."""

    data: Transition
    length: jax.Array


def init_replay(capacity_per_env: int, example: Transition) -> ReplayState:
    """An empty buffer shaped after ``example``, a Transition batched over environments ([num_envs, ...])."""
    data = jax.tree.map(lambda x: jnp.zeros((capacity_per_env,) + x.shape, x.dtype), example)
    return ReplayState(data=data, cursor=jnp.zeros((), jnp.int32), size=jnp.zeros((), jnp.int32))


def replay_bytes(replay: ReplayState) -> int:
    """Memory held by the stored arrays; also of a buffer that exists only as shapes (``jax.eval_shape``), so that
    its size is known before it is allocated."""
    return sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(replay.data))


def buffer_note(state: Any, per: str = "") -> str:
    """``"buffer 12.3 MiB{per} | "`` for a train state with a replay buffer, "" for one without (PPO)."""
    replay = getattr(state, "replay", None)
    return "" if replay is None else f"buffer {replay_bytes(replay) / 2**20:.1f} MiB{per} | "


def add(replay: ReplayState, step: Transition) -> ReplayState:
    """Write one vector step ([num_envs, ...] leaves) at the cursor, overwriting the oldest row once full."""
    capacity = replay.data.reward.shape[0]
    data = jax.tree.map(
        lambda buf, x: jax.lax.dynamic_update_index_in_dim(buf, x.astype(buf.dtype), replay.cursor, 0),
        replay.data,
        step,
    )
    return ReplayState(
        data=data,
        cursor=(replay.cursor + 1) % capacity,
        size=jnp.minimum(replay.size + 1, capacity),
    )


def close_rows(replay: ReplayState) -> ReplayState:
    """Mark every environment's newest stored step as the end of its episode, a truncation where it did not
    terminate: the episodes running now are abandoned (fresh ones start), so no window may run from them into
    whatever is stored next. ``next_obs`` of that row is the observation really reached, so the cut bootstraps
    from it as a time limit does. A buffer with nothing stored is returned as it is."""
    capacity = replay.data.reward.shape[0]
    newest = (replay.cursor - 1) % capacity
    row = jax.tree.map(lambda x: jax.lax.dynamic_index_in_dim(x, newest, 0, keepdims=False), replay.data)
    closed = row.truncated | ((replay.size > 0) & ~row.terminated)
    truncated = jax.lax.dynamic_update_index_in_dim(replay.data.truncated, closed, newest, 0)
    return replay._replace(data=replay.data._replace(truncated=truncated))


def draw_positions(replay: ReplayState, key: jax.Array, batch_size: int, n: int) -> tuple[jax.Array, jax.Array]:
    """Positions drawn uniformly over the stored steps whose whole n-step window is stored (n = 1: every stored
    step), each (row, env) equally likely.

    A start at logical offset o (0 = oldest stored row) is valid when o <= size - n, so the window o .. o+n-1 never
    reaches past the newest row, i.e. never crosses the write cursor. Requires size >= n.

    Returns: (row [batch], env [batch]) int32 indices into the buffer.
    """
    capacity, num_envs = replay.data.new.shape
    num_offsets = replay.size - n + 1
    oldest = (replay.cursor - replay.size) % capacity
    offset_key, env_key = jax.random.split(key)
    offset = jax.random.randint(offset_key, (batch_size,), 0, jnp.maximum(num_offsets, 1))
    env = jax.random.randint(env_key, (batch_size,), 0, num_envs)
    return (oldest + offset) % capacity, env


def sample_starts(replay: ReplayState, key: jax.Array, batch_size: int, n: int) -> tuple[jax.Array, jax.Array]:
    """Draw trajectory starts uniformly over stored agent steps whose whole n-step window is stored: uniform draws
    (:func:`draw_positions`) kept if they are agent steps (``new``), redrawn otherwise. Requires size >= n.

    Rejection sampling, in one vectorised round first: draw ``CANDIDATES_PER_SLOT * n * batch_size`` positions and
    keep the first ``batch_size`` agent steps in draw order (the accepted draws of an i.i.d. sequence are i.i.d.
    uniform over the agent steps, so this is exact). With hold limit L_max = n at least one step in n is an agent
    step, so the round is short only with negligible probability; a short round is topped up slot by slot by further
    rounds (a ``while_loop``), which keeps the result exact in every case.

    Returns: (row [batch], env [batch]) int32 indices into the buffer.
    """
    key, first_key = jax.random.split(key)
    candidate_row, candidate_env = draw_positions(replay, first_key, CANDIDATES_PER_SLOT * n * batch_size, n)
    candidate_new = replay.data.new[candidate_row, candidate_env]
    (first_accepted,) = jnp.nonzero(candidate_new, size=batch_size, fill_value=0)
    row, env = candidate_row[first_accepted], candidate_env[first_accepted]
    filled = jnp.arange(batch_size) < jnp.sum(candidate_new)

    def not_done(carry):
        _, _, _, accepted, rounds = carry
        return (~jnp.all(accepted)) & (rounds < MAX_REJECTION_ROUNDS)

    def redraw(carry):
        round_key, row, env, accepted, rounds = carry
        round_key, draw_key = jax.random.split(round_key)
        new_row, new_env = draw_positions(replay, draw_key, batch_size, n)
        row = jnp.where(accepted, row, new_row)
        env = jnp.where(accepted, env, new_env)
        return round_key, row, env, replay.data.new[row, env], rounds + 1

    carry = (key, row, env, filled, jnp.zeros((), jnp.int32))
    _, row, env, _, _ = jax.lax.while_loop(not_done, redraw, carry)
    return row, env


def episode_lengths(ended: jax.Array) -> jax.Array:
    """Valid length L of each window: steps up to and including the first episode end, at most n.

    Args: ended: [batch, n] bool, terminated or truncated at each step of the window.
    Returns: [batch] int32.
    """
    ends_before = jnp.cumsum(ended, axis=1) - ended
    return jnp.sum(ends_before == 0, axis=1).astype(jnp.int32)


def gather(replay: ReplayState, row: jax.Array, env: jax.Array, n: int) -> Trajectories:
    """The n-step windows starting at (row, env), wrapping around the ring, with their episode-cut lengths."""
    capacity = replay.data.reward.shape[0]
    rows = (row[:, None] + jnp.arange(n)[None, :]) % capacity  # [batch, n]
    envs = env[:, None]
    data = jax.tree.map(lambda buf: buf[rows, envs], replay.data)
    length = episode_lengths(data.terminated | data.truncated)
    return Trajectories(data=data, length=length)


def sample(replay: ReplayState, key: jax.Array, batch_size: int, n: int) -> Trajectories:
    """A minibatch of ``batch_size`` trajectories of up to n steps starting at uniformly drawn agent steps."""
    row, env = sample_starts(replay, key, batch_size, n)
    return gather(replay, row, env, n)


def sample_transitions(replay: ReplayState, key: jax.Array, batch_size: int) -> Transition:
    """A minibatch of ``batch_size`` single transitions drawn uniformly (with replacement) over all stored steps,
    as SAC samples: Transition leaves [batch, ...]. Requires size >= 1."""
    row, env = draw_positions(replay, key, batch_size, 1)
    return jax.tree.map(lambda buf: buf[row, env], replay.data)


class Windows(NamedTuple):
    """ACERAC's minibatch (:func:`sample_windows`): n-step windows with the step before each.

    data: Transition leaves [batch, n, ...], the rows t .. t+n-1 of each window.
    previous: Transition leaves [batch, ...], the row t-1 (meaningless where ``p`` is False).
    length: [batch] int32, valid steps L (1 <= L <= n): cut at the first episode end at or after t.
    p: [batch] bool, row t-1 is stored and belongs to the same episode as row t (it did not end an episode).
    row, env: [batch] int32, the buffer indices of row t, to read arrays stored beside the buffer
      (:func:`window_rows`).
    """

    data: Transition
    previous: Transition
    length: jax.Array
    p: jax.Array
    row: jax.Array
    env: jax.Array


def gather_windows(replay: ReplayState, row: jax.Array, env: jax.Array, n: int) -> Windows:
    """The n-step windows starting at (row, env) (:func:`gather`), with the row before each and whether it is in the
    same episode: it must be stored (row t is not the oldest stored row) and must not have ended an episode."""
    capacity = replay.data.reward.shape[0]
    windows = gather(replay, row, env, n)
    previous_row = (row - 1) % capacity
    previous = jax.tree.map(lambda buf: buf[previous_row, env], replay.data)
    oldest = (replay.cursor - replay.size) % capacity
    has_previous = (row - oldest) % capacity > 0
    p = has_previous & ~(previous.terminated | previous.truncated)
    return Windows(data=windows.data, previous=previous, length=windows.length, p=p, row=row, env=env)


def sample_windows(replay: ReplayState, key: jax.Array, batch_size: int, n: int) -> Windows:
    """``batch_size`` windows of up to n steps starting at positions drawn uniformly over every stored step whose
    whole n-step window is stored (:func:`draw_positions`; every step is an agent step, ACERAC never sustains),
    with the step before each (:func:`gather_windows`). Requires size >= n."""
    row, env = draw_positions(replay, key, batch_size, n)
    return gather_windows(replay, row, env, n)


def window_rows(stored: jax.Array, row: jax.Array, env: jax.Array, n: int) -> tuple[jax.Array, jax.Array]:
    """The window's rows of an array kept beside the buffer and written at its cursor ([capacity_per_env, num_envs,
    ...], as a Transition field is): (rows t .. t+n-1 [batch, n, ...], row t-1 [batch, ...]) for windows starting at
    (row, env) ([batch] each, from :class:`Windows`)."""
    capacity = stored.shape[0]
    rows = (row[:, None] + jnp.arange(n)[None, :]) % capacity
    return stored[rows, env[:, None]], stored[(row - 1) % capacity, env]
