"""The replay ring buffer (susacer_jax/core/replay.py): writes, wrap-around, episode cuts and agent-step sampling.

Rows are tagged with their global write index g (obs[..., 0] = g, reward = g + 100 env), so every expected content
is known by hand: after G writes into capacity C, physical row r holds the largest g < G with g % C == r.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from susacer_jax.core import replay


def _step(g, num_envs, new=None, terminated=None, truncated=None):
    """The vector step with global index g: obs = [g, env], reward = g + 100 env."""
    envs = np.arange(num_envs)
    falses = np.zeros(num_envs, bool)
    return replay.Transition(
        obs=jnp.asarray(np.stack([np.full(num_envs, g), envs], axis=1), jnp.float32),
        action=jnp.asarray((g + 0.5 * envs)[:, None], jnp.float32),
        reward=jnp.asarray(g + 100.0 * envs, jnp.float32),
        terminated=jnp.asarray(falses if terminated is None else terminated),
        truncated=jnp.asarray(falses if truncated is None else truncated),
        next_obs=jnp.asarray(np.stack([np.full(num_envs, g + 1), envs], axis=1), jnp.float32),
        new=jnp.asarray(np.ones(num_envs, bool) if new is None else new),
        forced=jnp.asarray(falses),
        log_prob=jnp.asarray(-g - 0.1 * envs, jnp.float32),
        p=jnp.full((num_envs,), 0.5, jnp.float32),
    )


_add = jax.jit(replay.add)
_sample_starts = jax.jit(replay.sample_starts, static_argnums=(2, 3))


def _filled(capacity, writes, num_envs, new_of=None, terminated_of=None, truncated_of=None):
    """A buffer after `writes` adds; the *_of(g) functions give each step's [num_envs] flags."""
    state = replay.init_replay(capacity, _step(0, num_envs))
    for g in range(writes):
        state = _add(
            state,
            _step(
                g,
                num_envs,
                None if new_of is None else new_of(g),
                None if terminated_of is None else terminated_of(g),
                None if truncated_of is None else truncated_of(g),
            ),
        )
    return state


# ---------------------------------------------------------------------------------------------------------------
# add / wrap-around
# ---------------------------------------------------------------------------------------------------------------


def test_add_wraps_and_overwrites_the_oldest_row():
    state = replay.init_replay(5, _step(0, 2))
    assert int(state.cursor) == 0 and int(state.size) == 0
    for g in range(7):
        state = replay.add(state, _step(g, 2))
        assert int(state.cursor) == (g + 1) % 5
        assert int(state.size) == min(g + 1, 5)
        if g == 5:
            # the 6th write replaced row 0 only: rows hold g = [5, 1, 2, 3, 4]
            np.testing.assert_array_equal(np.asarray(state.data.obs[:, 0, 0]), [5, 1, 2, 3, 4])
    # after 7 writes: rows hold g = [5, 6, 2, 3, 4]; cursor 7 % 5 = 2; size = capacity
    np.testing.assert_array_equal(np.asarray(state.data.obs[:, 0, 0]), [5, 6, 2, 3, 4])
    np.testing.assert_array_equal(np.asarray(state.data.reward[:, 1]), [105, 106, 102, 103, 104])
    np.testing.assert_array_equal(np.asarray(state.data.obs[:, 1, 1]), [1, 1, 1, 1, 1])
    np.testing.assert_array_equal(np.asarray(state.data.next_obs[:, 0, 0]), [6, 7, 3, 4, 5])
    np.testing.assert_allclose(np.asarray(state.data.log_prob[:, 1]), [-5.1, -6.1, -2.1, -3.1, -4.1], rtol=1e-6)
    assert state.data.new.dtype == jnp.bool_ and state.data.reward.dtype == jnp.float32
    assert state.data.obs.shape == (5, 2, 2) and state.data.action.shape == (5, 2, 1)


def test_add_casts_to_the_buffer_dtype():
    state = replay.init_replay(3, _step(0, 2))
    step = _step(4, 2)._replace(reward=jnp.asarray([1, 2], jnp.int32))
    state = replay.add(state, step)
    assert state.data.reward.dtype == jnp.float32
    np.testing.assert_array_equal(np.asarray(state.data.reward[0]), [1.0, 2.0])


def test_close_rows_truncates_each_envs_newest_step_unless_it_terminated():
    # 7 writes into 5 rows: the newest step (g = 6) sits in row 1; env 0 terminated there, env 2 was truncated.
    closed = replay.close_rows(_filled(5, 7, 3, terminated_of=lambda g: np.array([g == 6, False, False]),
                                       truncated_of=lambda g: np.array([False, False, g == 6])))
    truncated = np.asarray(closed.data.truncated)
    np.testing.assert_array_equal(truncated[1], [False, True, True])  # a terminal step stays a terminal one
    assert not truncated[[0, 2, 3, 4]].any()  # no other row changes
    np.testing.assert_array_equal(np.asarray(closed.data.terminated[1]), [True, False, False])
    # Closing twice is closing once; with the cursor at 0 the newest row is the last one.
    again = replay.close_rows(closed)
    np.testing.assert_array_equal(np.asarray(again.data.truncated), truncated)
    wrapped = np.asarray(replay.close_rows(_filled(4, 4, 2)).data.truncated)
    np.testing.assert_array_equal(wrapped, [[False, False]] * 3 + [[True, True]])
    # Nothing stored: nothing to close.
    empty = replay.init_replay(4, _step(0, 2))
    assert not np.asarray(replay.close_rows(empty).data.truncated).any()
    # After the cut, a window from the closed step ends there (length 1), not in the next episode's steps.
    after = _add(closed, _step(7, 3))
    np.testing.assert_array_equal(np.asarray(replay.gather(after, jnp.array([1, 1]), jnp.array([1, 2]), 2).length),
                                  [1, 1])


# ---------------------------------------------------------------------------------------------------------------
# episode_lengths / gather
# ---------------------------------------------------------------------------------------------------------------


def test_episode_lengths_hand_cases():
    ended = jnp.asarray(
        [
            [True, False, False, False],  # end at j=0 -> L = 1
            [False, False, False, False],  # no end -> L = n = 4
            [False, False, False, True],  # end at the last position -> L = 4
            [False, True, False, True],  # first end at j=1 -> L = 2
            [False, False, True, False],  # end at j=2 -> L = 3
            [True, True, False, False],  # two ends, first at j=0 -> L = 1
        ]
    )
    out = replay.episode_lengths(ended)
    np.testing.assert_array_equal(np.asarray(out), [1, 4, 4, 2, 3, 1])
    assert out.dtype == jnp.int32


def test_gather_wraps_around_the_ring():
    # capacity 5, 7 writes: rows hold g = [5, 6, 2, 3, 4]. Env 1 terminates at g = 5.
    state = _filled(5, 7, 2, terminated_of=lambda g: np.array([False, g == 5]))
    # a window of 4 from row 3 runs over rows 3, 4, 0, 1 = g 3, 4, 5, 6
    traj = replay.gather(state, jnp.asarray([3, 3, 4]), jnp.asarray([0, 1, 1]), 4)
    np.testing.assert_array_equal(np.asarray(traj.data.obs[..., 0]), [[3, 4, 5, 6], [3, 4, 5, 6], [4, 5, 6, 2]])
    np.testing.assert_array_equal(np.asarray(traj.data.reward[1]), [103, 104, 105, 106])
    # env 0 has no end -> L = 4; env 1 ends at g = 5: j = 2 from row 3 -> L = 3, j = 1 from row 4 -> L = 2
    np.testing.assert_array_equal(np.asarray(traj.length), [4, 3, 2])
    assert traj.data.action.shape == (3, 4, 1)


# ---------------------------------------------------------------------------------------------------------------
# sample_starts
# ---------------------------------------------------------------------------------------------------------------


def _check_uniform(rows, envs, valid_cells):
    """Every draw is a valid cell; each cell's frequency is 1/K within 5 binomial SEs sqrt(q(1-q)/N)."""
    draws = list(zip(rows.tolist(), envs.tolist(), strict=True))
    assert set(draws) <= set(valid_cells), set(draws) - set(valid_cells)
    total, q = len(draws), 1.0 / len(valid_cells)
    standard_error = math.sqrt(q * (1 - q) / total)
    counts = {cell: 0 for cell in valid_cells}
    for cell in draws:
        counts[cell] += 1
    for cell, count in counts.items():
        assert abs(count / total - q) < 5 * standard_error, (cell, count / total, q)


# Not full: capacity 12, 3 envs, 8 writes (rows = g), n = 3: valid offsets 0..8-3 = 0..5.
NEW_A = np.array(
    [
        # g: 0  1  2  3  4  5  6  7
        [1, 0, 0, 1, 1, 0, 1, 1],  # env 0: valid agent steps at g 0, 3, 4 (6, 7 would cross the cursor)
        [1, 1, 0, 0, 0, 1, 1, 0],  # env 1: 0, 1, 5 (6 excluded)
        [0, 0, 1, 0, 1, 0, 0, 1],  # env 2: 2, 4 (7 excluded)
    ],
    bool,
).T
VALID_A = [(0, 0), (3, 0), (4, 0), (0, 1), (1, 1), (5, 1), (2, 2), (4, 2)]


def test_sample_starts_uniform_over_agent_steps_not_full():
    state = _filled(12, 8, 3, new_of=lambda g: NEW_A[g])
    assert int(state.size) == 8 and int(state.cursor) == 8
    rows, envs = _sample_starts(state, jax.random.PRNGKey(0), 20_000, 3)
    rows, envs = np.asarray(rows), np.asarray(envs)
    assert rows.dtype == np.int32 and envs.dtype == np.int32
    _check_uniform(rows, envs, VALID_A)


def _new_b(g):
    # env e is an agent step at g where (g + e) % 3 == 0; every env is also new at g = 11, 12
    return np.array([(g + e) % 3 == 0 or g >= 11 for e in range(3)])


def test_sample_starts_after_wrap_never_crosses_the_cursor():
    # capacity 8, 13 writes: cursor = 13 % 8 = 5; rows 5, 6, 7 hold g = 5, 6, 7 and rows 0..4 hold g = 8..12.
    # Oldest is g = 5 (offset 0); valid offsets 0..8-3 = 0..5 are g = 5..10 = rows 5, 6, 7, 0, 1, 2.
    # g = 11, 12 (rows 3, 4) are agent steps in every env but their windows would cross the cursor.
    state = _filled(8, 13, 3, new_of=_new_b)
    assert int(state.cursor) == 5 and int(state.size) == 8
    # valid agent steps: env 0: g 6, 9 -> rows 6, 1; env 1: g 5, 8 -> rows 5, 0; env 2: g 7, 10 -> rows 7, 2
    valid = [(6, 0), (1, 0), (5, 1), (0, 1), (7, 2), (2, 2)]
    rows, envs = _sample_starts(state, jax.random.PRNGKey(1), 20_000, 3)
    _check_uniform(np.asarray(rows), np.asarray(envs), valid)


def test_sample_starts_with_exactly_n_rows_stored():
    # size = n = 3: the only valid offset is 0 (row 0); env 1 is the only agent step there.
    state = _filled(10, 3, 2, new_of=lambda g: np.array([g > 0, True]))
    rows, envs = _sample_starts(state, jax.random.PRNGKey(2), 500, 3)
    np.testing.assert_array_equal(np.asarray(rows), 0)
    np.testing.assert_array_equal(np.asarray(envs), 1)


def test_sample_starts_rare_agent_steps_top_up_after_the_vectorised_round():
    # 40 writes, 2 envs, n = 3: valid offsets 0..37 (76 cells), agent steps only at (g 5, env 0), (g 20, env 1) and
    # (g 33, env 0): 3 of 76 cells. The first round draws 2 * n * 2000 = 12000 candidates and expects ~474 keeps,
    # far short of 2000, so the rejection rounds must fill the rest, still uniformly over the three cells.
    agent_steps = {(5, 0), (20, 1), (33, 0)}
    state = _filled(64, 40, 2, new_of=lambda g: np.array([(g, e) in agent_steps for e in range(2)]))
    assert 2 * 3 * 2000 * 3 / 76 < 2000 and replay.CANDIDATES_PER_SLOT == 2
    rows, envs = _sample_starts(state, jax.random.PRNGKey(4), 2000, 3)
    _check_uniform(np.asarray(rows), np.asarray(envs), sorted(agent_steps))


def test_sampled_trajectories_are_contiguous_agent_starts_cut_at_episode_ends():
    # capacity 8, 13 writes as above, now with episode ends: env 0 terminates at g % 4 == 3, env 1 truncates at
    # g % 5 == 1, env 2 never ends. Windows of n = 3.
    n = 3
    state = _filled(
        8,
        13,
        3,
        new_of=_new_b,
        terminated_of=lambda g: np.array([g % 4 == 3, False, False]),
        truncated_of=lambda g: np.array([False, g % 5 == 1, False]),
    )
    batch = jax.jit(replay.sample, static_argnums=(2, 3))(state, jax.random.PRNGKey(3), 2000, n)
    g = np.asarray(batch.data.obs[..., 0]).astype(int)  # [batch, n] global indices
    env = np.asarray(batch.data.obs[..., 1]).astype(int)
    length = np.asarray(batch.length)
    # The start is an agent step, at most g = 13 - 3 = 10, and the window runs over consecutive writes of one env
    # (a window crossing the cursor would jump from g = 12 to g = 5).
    assert np.all(np.asarray(batch.data.new[:, 0]))
    assert np.all(g[:, 0] <= 10) and np.all(g[:, 0] >= 5)
    np.testing.assert_array_equal(g, g[:, :1] + np.arange(n)[None, :])
    assert np.all(env == env[:, :1])
    # Expected L from the episode-end rule, written per trajectory.
    for i in range(len(length)):
        expected = n
        for j in range(n):
            gj, e = g[i, j], env[i, 0]
            if (e == 0 and gj % 4 == 3) or (e == 1 and gj % 5 == 1):
                expected = j + 1
                break
        assert length[i] == expected
    # Both cut and uncut windows occur.
    assert np.any(length < n) and np.any(length == n)


# ---------------------------------------------------------------------------------------------------------------
# replay_bytes
# ---------------------------------------------------------------------------------------------------------------


def test_replay_bytes_by_hand():
    example = replay.Transition(
        obs=jnp.zeros((2, 3)),
        action=jnp.zeros((2, 1)),
        reward=jnp.zeros((2,)),
        terminated=jnp.zeros((2,), bool),
        truncated=jnp.zeros((2,), bool),
        next_obs=jnp.zeros((2, 3)),
        new=jnp.zeros((2,), bool),
        forced=jnp.zeros((2,), bool),
        log_prob=jnp.zeros((2,)),
        p=jnp.zeros((2,)),
    )
    state = replay.init_replay(10, example)
    # per env and row: obs 3*4 + action 4 + reward 4 + 4 bools * 1 + next_obs 3*4 + log_prob 4 + p 4 = 44 bytes;
    # 44 * 2 envs * 10 rows = 880
    assert replay.replay_bytes(state) == 880
    assert int(state.size) == 0 and int(state.cursor) == 0
    # The same from the buffer's shapes alone, before anything is allocated (the memory check reads these).
    assert replay.replay_bytes(jax.eval_shape(lambda e: replay.init_replay(10, e), example)) == 880


# ---------------------------------------------------------------------------------------------------------------
# whether the buffer fits in memory (susacer_jax/run/plan.py check_memory, device_memory)
# ---------------------------------------------------------------------------------------------------------------


def _tiny_agent(algo, *overrides):
    from conftest import ALGOS, compose_config

    from susacer_jax.run.plan import build_agent, make_env, plan_run

    cfg = compose_config(*ALGOS[algo], *overrides)
    plan = plan_run(cfg)
    env = make_env(cfg, cfg.num_envs)
    return plan, build_agent(plan, env), env


def test_a_buffer_larger_than_the_memory_stops_naming_the_field_and_what_fits():
    from susacer_jax.config import ConfigError
    from susacer_jax.run.plan import check_memory

    plan, agent, env = _tiny_agent("susacer")  # inverted pendulum, 4 envs, buffer_size 4000
    # Per env and row: obs and next_obs 4 * 4 each, action 1 * 4, reward 4, 4 bools, log_prob 4, p 4 = 52 bytes;
    # 1000 rows per env * 4 envs * 52 = 208000 bytes of replay.
    state = jax.eval_shape(agent.init, jax.random.PRNGKey(0), plan.hyper)
    assert replay.replay_bytes(state.replay) == 208_000
    total = sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(state))
    check_memory(plan, agent, env, memory=(total, "a device of exactly that size"))  # fits: nothing raised
    check_memory(plan, agent, env, memory=(None, "a device that reports nothing"))  # unknown: not checked
    with pytest.raises(ConfigError) as error:
        check_memory(plan, agent, env, memory=(total - 1, "a test device"))
    # One byte short: one row of 4 envs less fits, 3996 rows in all.
    message = str(error.value)
    assert message.startswith("algo.buffer_size=4000 needs 208000 bytes (")
    assert f"{total} with the rest of the train state, more than the {total - 1} bytes of a test device" in message
    assert message.endswith("; algo.buffer_size <= 3996 fits") and "\n" not in message
    with pytest.raises(ConfigError, match="no buffer of num_envs=4 rows or more fits"):
        check_memory(plan, agent, env, memory=(total - 208_000 + 51, "a test device"))


def test_training_with_a_buffer_beyond_the_hosts_memory_stops_before_anything_is_written(tmp_path):
    from conftest import ALGOS, compose_config

    from susacer_jax.config import ConfigError
    from susacer_jax.run.loop import train

    # 1e10 rows per env of 52 bytes: 2 TB, more than any test machine's memory. Without the check, the train
    # state's allocation would fail inside XLA (or the host's memory would run out).
    for algo in ("susacer", "sac"):
        cfg = compose_config(*ALGOS[algo], "algo.buffer_size=40000000000")
        with pytest.raises(ConfigError, match=r"^algo\.buffer_size=40000000000 needs 2080000000000 bytes .* of the "
                                              r"host's physical memory; algo\.buffer_size <= \d+ fits$"):
            train(cfg, tmp_path / algo, log=lambda *_: None)
        assert not (tmp_path / algo).exists()


def test_device_memory_reads_an_accelerators_limit_and_the_hosts_memory_for_cpus():
    from susacer_jax.run.plan import device_memory

    class Accelerator:
        platform, id = "gpu", 0

        def __init__(self, stats):
            self.stats = stats

        def memory_stats(self):
            return self.stats

    assert device_memory([Accelerator({"bytes_limit": 80 * 2**30, "bytes_in_use": 0})]) == (
        80 * 2**30, "gpu device 0 (bytes_limit of its memory_stats)")
    assert device_memory([Accelerator(None)])[0] is None
    limit, where = device_memory(jax.devices("cpu"))
    assert where == "the host's physical memory" and limit > 2**28


@pytest.mark.parametrize("capacity, writes", [(4, 4), (4, 9)])
def test_size_and_cursor_after_many_writes(capacity, writes):
    state = _filled(capacity, writes, 1)
    assert int(state.size) == min(writes, capacity)
    assert int(state.cursor) == writes % capacity
