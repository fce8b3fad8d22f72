"""From a composed config to what a run needs: every field checked, the algorithm's static config and swept
``Hyper``, the loop's step counts (``plan_run``), and the agent on an env (``build_agent``).

Every check of a field runs before any environment is built or anything compiles, and fails with one line that
names the field and what is allowed (``susacer_jax.config.ConfigError``). The one check that needs the env, whether
the replay buffer fits in memory (``check_memory``), runs in ``build_agent``: after the env is built, before the
train state is allocated or anything compiles.
"""

import dataclasses
import math
import os
from collections.abc import Sequence
from typing import Any

import jax

import envs
from susacer_jax import time_scale
from susacer_jax.algos import lookup
from susacer_jax.config import ConfigError, number, value_at
from susacer_jax.core import replay
from susacer_jax.run import checkpoint
from susacer_jax.run.checkpoint import CheckpointSettings


@dataclasses.dataclass(frozen=True)
class RunPlan:
    """What the trainer derives from a config: the static shapes, the swept numbers, the loop's step counts and
    every other setting the loop reads (so that it reads no config)."""

    algo_name: str  # its key in susacer_jax.algos.REGISTRY
    algo: Any  # the algorithm's static config (has vector_steps_per_cycle and updates_per_cycle)
    hyper: Any  # the algorithm's Hyper: float32 arrays a sweep varies
    steps_per_chunk: int  # environment steps between evaluations, a whole number of cycles
    cycles_per_chunk: int
    num_chunks: int
    env_steps: int  # total environment steps that will run (total_timesteps rounded up to whole chunks)
    seed: int
    num_envs: int  # training environments
    eval_episodes: int  # evaluation episodes (one environment each)
    checkpoint: CheckpointSettings  # checkpoint.*, checked
    logger: Any  # logger.*: what RunLogger writes (console, TensorBoard)
    resume: bool  # continue from the run folder's newest valid checkpoint


def plan_run(cfg: Any) -> RunPlan:
    """Check the config and derive the run's static config, swept numbers and step counts, from the config as
    ``env.time_scale`` scales it (``susacer_jax.time_scale.scaled_config``)."""
    scaled = time_scale.scaled_config(cfg)
    try:
        return _plan(scaled)
    except ConfigError as error:
        raise time_scale.explain(error, cfg) from None


def _plan(cfg: Any) -> RunPlan:
    algorithm = lookup(value_at(cfg, "algo.name"))
    num_envs = number(cfg, "num_envs", integer=True, low=1)
    total_timesteps = number(cfg, "total_timesteps", integer=True, low=1)
    seed = int(number(cfg, "seed", integer=True, low=0))
    eval_interval = number(cfg, "eval.interval", integer=True, low=1)
    eval_episodes = int(number(cfg, "eval.episodes", integer=True, low=1))
    algo, hyper = algorithm.plan(cfg, num_envs)
    steps_per_cycle = num_envs * algo.vector_steps_per_cycle
    cycles_per_chunk = math.ceil(eval_interval / steps_per_cycle)
    steps_per_chunk = cycles_per_chunk * steps_per_cycle
    num_chunks = math.ceil(total_timesteps / steps_per_chunk)
    return RunPlan(
        algo_name=algorithm.name,
        algo=algo,
        hyper=hyper,
        steps_per_chunk=steps_per_chunk,
        cycles_per_chunk=cycles_per_chunk,
        num_chunks=num_chunks,
        env_steps=num_chunks * steps_per_chunk,
        seed=seed,
        num_envs=num_envs,
        eval_episodes=eval_episodes,
        checkpoint=checkpoint.settings(cfg),
        logger=cfg.get("logger"),
        resume=bool(cfg.get("resume")),
    )


def make_env(cfg: Any, num_envs: int, spread: bool = False) -> envs.VecEnv:
    """The env of a run's config (``env.*``), ``num_envs`` copies: training takes ``num_envs``, evaluation
    ``eval.episodes``. ``spread``: split a Brax env's physics over this process's CPU devices (envs.make)."""
    env = cfg.env
    return envs.make(env.name, env.backend, num_envs, env.episode_length, spread=spread,
                     time_scale=time_scale.time_scale_of(cfg))


def build_agent(plan: RunPlan, env: envs.VecEnv):
    """The agent of a run (its algorithm on ``env``); train, evaluate and render all build it here. Its train state
    must fit in memory (``check_memory``)."""
    agent = lookup(plan.algo_name).make(env, plan.algo)
    check_memory(plan, agent, env)
    return agent


def device_memory(devices: Sequence[jax.Device] | None = None) -> tuple[int | None, str]:
    """(bytes, where they are) that a train state on ``devices[0]`` (default: JAX's default devices) may take: an
    accelerator's ``bytes_limit`` (``memory_stats()``, the pool JAX's allocator may use), or for CPU devices, which
    share the host's memory and report none, the host's physical memory (None where unknown). Physical rather
    than available memory: the check then refuses only what can never fit, and does not depend on what else runs."""
    device = (devices or jax.devices())[0]
    if device.platform == "cpu":
        try:
            return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"), "the host's physical memory"
        except (AttributeError, OSError, ValueError):
            return None, "the host's memory"
    limit = (device.memory_stats() or {}).get("bytes_limit")
    return limit, f"{device.platform} device {device.id} (bytes_limit of its memory_stats)"


def check_memory(plan: RunPlan, agent: Any, env: envs.VecEnv, memory: tuple[int | None, str] | None = None) -> None:
    """ConfigError naming ``algo.buffer_size``, with the bytes it needs and the largest size that fits, when the
    train state of an algorithm with a replay buffer is larger than ``memory`` (default: ``device_memory()``): a
    buffer that cannot fit stops here, before anything is allocated or compiled, rather than failing inside XLA's
    allocator after minutes of compilation. The bytes come from the state's shapes (``jax.eval_shape`` traces
    ``init`` and allocates nothing). The whole state counts, on one device: an accelerator holds it whole (nothing
    is split there), and CPU devices that split it share the host's memory."""
    capacity = getattr(plan.algo, "capacity_per_env", None)
    if capacity is None:  # no replay (PPO)
        return
    limit, where = device_memory() if memory is None else memory
    if limit is None:
        return
    shapes = jax.eval_shape(agent.init, jax.random.PRNGKey(0), plan.hyper)
    buffer = replay.replay_bytes(shapes.replay)
    total = sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(shapes))
    if total <= limit:
        return
    rows = capacity * env.num_envs
    row_bytes = buffer // rows
    fitting = (limit - (total - buffer)) // row_bytes // env.num_envs * env.num_envs
    scaled = f" (as env.time_scale={env.time_scale} scales it)" if env.time_scale > 1 else ""
    fits = (f"algo.buffer_size <= {fitting} fits" if fitting >= env.num_envs else
            f"no buffer of num_envs={env.num_envs} rows or more fits beside the rest of the train state")
    raise ConfigError(
        f"algo.buffer_size={rows}{scaled} needs {buffer} bytes ({buffer / 2**30:.2f} GiB: {capacity} rows per env x "
        f"num_envs={env.num_envs} x {row_bytes} bytes), {total} with the rest of the train state, more than the "
        f"{limit} bytes of {where}; {fits}"
    )
