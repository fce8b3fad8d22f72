"""The two builders of what the training loop drives (``Program``): ``single_program``, one run compiled
unbatched, and ``VmappedProgram``, the points of a sweep compiled as one vmapped program and run in pieces.

Both give the loop the same interface: a compiled chunk and evaluator, and each point's own train state out of the
program's (``split``) and back (``join``), so a sweep point's run folder is a single run's.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec
from omegaconf import DictConfig

import envs
from susacer_jax.core.replay import ReplayState, buffer_note
from susacer_jax.run.evaluation import make_evaluator
from susacer_jax.run.plan import RunPlan, build_agent, make_env


@dataclasses.dataclass
class Program:
    """K runs of one plan compiled as one program: what the loop drives. A single run is the program of one point
    (``single_program``, unbatched); a sweep piece is a vmapped one (``VmappedProgram``, run by ``susacer_jax.sweep``).

    ``chunk(state) -> (state, metrics)`` and ``evaluate(state, index) -> EvalResult`` are compiled; metrics are
    {name: [K]} and the evaluation's arrays [K, episodes]. ``split(state)`` gives each point's own train state (what its
    checkpoint holds) and ``join(states)`` the program's state from them (a resume). ``begin_episodes(state, chunk)``
    starts fresh episodes (host simulators; None where the state holds the whole simulator).
    """

    plan: RunPlan
    train_env: envs.VecEnv
    state: Any  # the initial train state
    chunk: Callable[[Any], tuple[Any, dict]]
    evaluate: Callable[[Any, int], Any]  # -> run.evaluation.EvalResult of numpy arrays [K, episodes]
    split: Callable[[Any], list[Any]]
    join: Callable[[list[Any]], Any]
    compile_s: float
    start_line: str  # what the log's first line says of the program
    summary: dict  # fields every point's summary.json gets from the program
    begin_episodes: Callable[[Any, int], Any] | None = None


def single_program(cfg: DictConfig, plan: RunPlan) -> Program:
    """The program of one run: its agent's init, chunk and evaluator, compiled ahead of time, unbatched."""
    # spread: with several CPU devices (the CLI makes one per core) the physics is split over them (envs/sharding.py).
    train_env = make_env(cfg, plan.num_envs, spread=True)
    eval_env = make_env(cfg, plan.eval_episodes, spread=True)
    agent = build_agent(plan, train_env)
    init_key, eval_key = run_keys(plan.seed)

    def train_chunk(state):
        return agent.train_chunk(state, plan.cycles_per_chunk)

    def evaluate(params, key):
        return make_evaluator(eval_env, agent.mean_action)(params, key)

    state = jax.jit(agent.init)(init_key, plan.hyper)
    compile_start = time.perf_counter()
    shardings, place = {}, (lambda s: s)
    if train_env.devices > 1:
        # The physics is split over several devices: each chunk hands the state back laid out as it came in, so
        # one compiled chunk takes every chunk's output (and the metrics come back whole).
        layout = jax.tree.map(lambda x: x.sharding, state)
        shardings = {"in_shardings": (layout,), "out_shardings": (layout, train_env.layout.whole)}
        place = functools.partial(jax.device_put, device=layout)
    compiled_chunk = jax.jit(train_chunk, donate_argnums=0, **shardings).lower(state).compile()
    compiled_eval = jax.jit(evaluate).lower(state.actor_params, eval_key).compile()
    begin = None
    # A host simulator's state lives in its processes, outside the train state: its runs start fresh episodes at
    # every evaluation boundary, so that a resumed run continues exactly as the uninterrupted one does.
    if train_env.backend in envs.HOST_BACKENDS:
        compiled_begin = jax.jit(agent.begin_episodes, donate_argnums=0).lower(state, init_key).compile()
        begin = lambda state, chunk: compiled_begin(state, episodes_key(init_key, chunk))  # noqa: E731
    compile_s = time.perf_counter() - compile_start

    def chunk(state):
        state, metrics = compiled_chunk(state)
        return state, {k: np.asarray(v)[None] for k, v in jax.device_get(metrics).items()}

    def evaluate_at(state, index):
        result = jax.device_get(compiled_eval(state.actor_params, evaluation_key(eval_key, index)))
        return jax.tree.map(lambda x: np.asarray(x)[None], result)

    replay_ratio = plan.algo.updates_per_cycle / (plan.algo.vector_steps_per_cycle * train_env.num_envs)
    split_note = f" split over {train_env.devices} cpu devices" if train_env.devices > 1 else ""
    if train_env.time_scale > 1:
        split_note += f" | control step {1000 * train_env.dt:.4g} ms (env.time_scale={train_env.time_scale})"
    start_line = (
        f"susacer_jax | devices {jax.devices()} | env {train_env.name} ({train_env.backend}, obs "
        f"{train_env.obs_size}, act {train_env.action_size}) | algo {plan.algo_name} | num_envs {train_env.num_envs}"
        f"{split_note} | {plan.env_steps} env steps | replay ratio {replay_ratio:g} updates/env step "
        f"({plan.algo.updates_per_cycle} per {plan.algo.vector_steps_per_cycle} vector steps) | "
        # A split run's replay buffer is split by environment as the physics is (algos/parallel.keep_split).
        + buffer_note(state, f" split over {train_env.devices} devices" if train_env.devices > 1 else "")
        + f"compile {compile_s:.1f} s"
    )
    return Program(plan=plan, train_env=train_env, state=state, chunk=chunk, evaluate=evaluate_at,
                   split=lambda state: [state], join=lambda states: place(states[0]), compile_s=compile_s,
                   start_line=start_line, summary={"devices": train_env.devices}, begin_episodes=begin)


def evaluation_key(eval_key: jax.Array, index: int) -> jax.Array:
    """The key of evaluation ``index`` (0 = before training) of a run whose evaluation key is ``eval_key``."""
    return jax.random.fold_in(eval_key, index)


def run_keys(seed: int) -> tuple[jax.Array, jax.Array]:
    """(init key, evaluation key) of a run with ``seed``."""
    init_key, eval_key = jax.random.split(jax.random.PRNGKey(seed))
    return init_key, eval_key


def episodes_key(init_key: jax.Array, chunk: int) -> jax.Array:
    """The key of the fresh episodes a host-simulator run begins after chunk ``chunk`` (agent.begin_episodes)."""
    return jax.random.fold_in(init_key, chunk)


def piece_layout(num_points: int, max_parallel: int | None, num_devices: int) -> tuple[int, int, int]:
    """(pieces, points per piece, devices used): equal pieces of at most max_parallel real points each, the piece
    size rounded up to a multiple of the devices used (short pieces are padded)."""
    limit = num_points if max_parallel is None else min(max_parallel, num_points)
    pieces = math.ceil(num_points / limit)
    size = math.ceil(num_points / pieces)
    devices = min(num_devices, size)
    return pieces, math.ceil(size / devices) * devices, devices


def _state_layout(state_type: type, batched: Any, shared: Any):
    """A prefix tree shaped like the algorithm's train state (a NamedTuple): ``shared`` for the counters that are
    equal at every point of a program (environment steps, updates and, if it has a replay buffer, the buffer's
    cursor and size), ``batched`` elsewhere."""
    layout = state_type(*[batched] * len(state_type._fields))._replace(env_steps=shared, updates=shared)
    if "replay" in state_type._fields:
        layout = layout._replace(replay=ReplayState(data=batched, cursor=shared, size=shared))
    return layout


def _unbatch_counters(state):
    """The batched state with the shared counters (see :func:`_state_layout`) taken from the first point."""
    state = state._replace(env_steps=state.env_steps[0], updates=state.updates[0])
    if "replay" in type(state)._fields:
        state = state._replace(replay=state.replay._replace(cursor=state.replay.cursor[0], size=state.replay.size[0]))
    return state


MEMORY_FRACTION = 0.5  # of the devices' memory that one piece's train states may take when max_parallel is None


def memory_budget(devices: Sequence[jax.Device]) -> int | None:
    """Bytes one piece's train states may take: MEMORY_FRACTION of the accelerators' memory, or of the host's
    available memory for CPU devices (they share it); None if unknown."""
    if devices[0].platform == "cpu":
        try:
            return int(MEMORY_FRACTION * os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (AttributeError, OSError, ValueError):
            return None
    limits = [(device.memory_stats() or {}).get("bytes_limit") for device in devices]
    return int(MEMORY_FRACTION * sum(limits)) if all(limits) else None


def devices_of(tree) -> int:
    """How many devices the arrays of ``tree`` live on (the sharded state: the mesh size)."""
    return len({device for leaf in jax.tree.leaves(tree) for device in leaf.devices()})


def stack_trees(trees):
    """The trees stacked leaf by leaf along a new leading axis."""
    return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)


class VmappedProgram:
    """The points of one sweep program (how many: ``points``; ``plan`` and ``config``: the first point's, as they
    share everything but their swept numbers) as vmapped functions: the env, the agent and the three batched
    functions (init, chunk, evaluation), sharded over a 1-D device mesh; the chunk and the evaluator are compiled
    once and serve every piece."""

    def __init__(self, plan: RunPlan, config: DictConfig, points: int, max_parallel: int | None):
        self.plan = plan
        self.train_env = make_env(config, plan.num_envs)
        eval_env = make_env(config, plan.eval_episodes)
        agent = build_agent(plan, self.train_env)
        evaluate_one = make_evaluator(eval_env, agent.mean_action)

        all_devices = jax.devices()
        state_shape = jax.eval_shape(agent.init, jax.random.PRNGKey(0), plan.hyper)  # traces, compiles nothing
        self.bytes_per_point = sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(state_shape))
        self.capped = None
        if max_parallel is None:  # all points at once, unless their train states would not fit in memory
            budget = memory_budget(all_devices)
            if budget is not None and self.bytes_per_point * points > budget:
                max_parallel = self.capped = max(1, budget // self.bytes_per_point)
        self.num_pieces, self.piece_size, self.num_devices = piece_layout(
            points, max_parallel, len(all_devices))
        self.platform = all_devices[0].platform
        mesh = Mesh(np.array(all_devices[: self.num_devices]), ("sweep",))
        self.sharded = NamedSharding(mesh, PartitionSpec("sweep"))  # leading sweep axis split over the devices
        # The counters that are the same at every point of a program stay unbatched under vmap: with them, the
        # "learning has started" test stays a real lax.cond (a batched predicate turns it into a select that runs
        # the updates at every cycle, also before learning starts) and the replay write at the shared cursor stays
        # an in-place dynamic-update-slice (a batched cursor turns it into a scatter).
        state_type = type(state_shape)
        self.axes = axes = _state_layout(state_type, 0, None)
        self.state_sharding = state_sharding = _state_layout(state_type, self.sharded,
                                                             NamedSharding(mesh, PartitionSpec()))

        def init(keys, hyper):
            return _unbatch_counters(jax.vmap(agent.init)(keys, hyper))

        def train_chunk(state):
            chunk = jax.vmap(lambda s: agent.train_chunk(s, plan.cycles_per_chunk), in_axes=(axes,), out_axes=(axes, 0))
            return chunk(state)

        def evaluate(params, keys):
            return jax.vmap(evaluate_one)(params, keys)

        self.init = jax.jit(init, in_shardings=(self.sharded, self.sharded), out_shardings=state_sharding)
        self.chunk_jit = jax.jit(
            train_chunk, in_shardings=(state_sharding,), out_shardings=(state_sharding, self.sharded), donate_argnums=0
        )
        self.eval_jit = jax.jit(evaluate, in_shardings=(self.sharded, self.sharded), out_shardings=self.sharded)
        self.compiled_chunk = self.compiled_eval = None

    def point_state(self, state, i: int):
        """Point ``i``'s own train state (what a single run of it would hold) from the piece's batched state."""
        return jax.tree.map(lambda axis, sub: sub if axis is None else jax.tree.map(lambda x: x[i], sub),
                            self.axes, state, is_leaf=lambda x: x is None)

    def batched_state(self, states):
        """The piece's batched state from its points' own states (a resumed piece), laid out as ``init`` lays it."""
        stacked = jax.tree.map(lambda axis, *subs: subs[0] if axis is None else stack_trees(subs), self.axes, *states,
                               is_leaf=lambda x: x is None)
        return jax.device_put(stacked, self.state_sharding)

    def compile(self, state, eval_keys) -> float:
        """Compile the chunk and the evaluator for this piece size (first piece only); returns seconds spent."""
        if self.compiled_chunk is not None:
            return 0.0
        start = time.perf_counter()
        self.compiled_chunk = self.chunk_jit.lower(state).compile()
        self.compiled_eval = self.eval_jit.lower(state.actor_params, eval_keys).compile()
        return time.perf_counter() - start

    def evaluate(self, state, eval_keys, index: int):
        keys = jax.vmap(jax.random.fold_in, in_axes=(0, None))(eval_keys, index)
        return jax.device_get(self.compiled_eval(state.actor_params, keys))
