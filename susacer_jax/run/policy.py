"""A run's trained policy read back from its checkpoints: ``load_policy`` (the actor on any backend of the run's
env) and ``evaluate_run`` (mean-action episodes; with the run's seed, backend and episode count it draws the same
episodes as the run's evaluation at that step, so it reproduces that row of evaluations.csv)."""

import json
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np
from omegaconf import OmegaConf

from susacer_jax.config import ConfigError
from susacer_jax.files import write_atomic
from susacer_jax.run import checkpoint
from susacer_jax.run.checkpoint import CheckpointError
from susacer_jax.run.evaluation import make_evaluator
from susacer_jax.run.plan import build_agent, make_env, plan_run
from susacer_jax.run.programs import evaluation_key, run_keys


class Policy(NamedTuple):
    """A run's trained actor, loaded for acting on one backend."""

    cfg: Any  # the run's config (OmegaConf), with env.backend as asked
    checkpoint: Any  # susacer_jax.run.checkpoint.Checkpoint
    env: Any  # envs.VecEnv with num_envs environments of the asked backend
    agent: Any  # the run's agent, built on env (for mean_action)
    actor_params: Any


def load_policy(run_dir: Path, step: int | None = None, backend: str | None = None, num_envs: int = 1,
                log=print) -> Policy:
    """The actor of the run in ``run_dir`` at checkpoint ``step`` (None: newest valid), on ``backend``."""
    if not (run_dir / "config.yaml").is_file():
        raise ConfigError(f"{run_dir} is not a run folder (it has no config.yaml)")
    cfg = OmegaConf.load(run_dir / "config.yaml")
    if backend is not None:
        cfg.env.backend = backend
    plan = plan_run(cfg)
    ckpt = checkpoint.latest_valid(run_dir, log, step=step)
    if ckpt is None:
        raise CheckpointError(f"{run_dir} has no valid checkpoint (was it run with checkpoint.every=0?)")
    env = make_env(cfg, num_envs)
    agent = build_agent(plan, env)
    like = jax.eval_shape(agent.init, jax.random.PRNGKey(0), plan.hyper).actor_params
    return Policy(cfg, ckpt, env, agent, checkpoint.restore_actor(ckpt, like))


def evaluate_run(run_dir: str | Path, episodes: int | None = None, step: int | None = None,
                 backend: str | None = None, seed: int | None = None, log=print) -> dict:
    """Evaluate a run's checkpoint; returns (and writes) the result: returns, lengths and their statistics."""
    run_dir = Path(run_dir)
    if episodes is None:  # the run's own count, so that its evaluation is reproduced
        config_path = run_dir / "config.yaml"
        episodes = OmegaConf.load(config_path).eval.episodes if config_path.is_file() else 1
    policy = load_policy(run_dir, step, backend, num_envs=episodes, log=log)
    env = policy.env
    seed = policy.cfg.seed if seed is None else seed
    index = policy.checkpoint.loop["chunk"]  # the run's evaluation at this checkpoint's step used this key
    key = evaluation_key(run_keys(seed)[1], index)
    result = jax.device_get(jax.jit(make_evaluator(env, policy.agent.mean_action))(policy.actor_params, key))
    returns = np.asarray(result.returns, np.float64)
    summary = {
        "run_dir": str(run_dir), "checkpoint_step": policy.checkpoint.step, "env": policy.cfg.env.name,
        "backend": env.backend, "seed": int(seed), "episodes": int(episodes),
        "return_mean": float(returns.mean()), "return_std": float(returns.std()),
        "return_min": float(returns.min()), "return_max": float(returns.max()),
        "episode_length_mean": float(np.mean(result.lengths)),
        "returns": returns.tolist(), "lengths": np.asarray(result.lengths).tolist(),
        # the env's own parts of its steps (run/evaluation.py), per-step means over each episode, then over episodes
        **{f"env_{k}": float(np.mean(v)) for k, v in result.info.items()},
    }
    out = run_dir / "evaluate" / f"step_{policy.checkpoint.step}-{env.backend}-seed{seed}-{episodes}ep.json"
    out.parent.mkdir(exist_ok=True)
    write_atomic(out, json.dumps(summary, indent=2) + "\n")
    log(f"{run_dir} | checkpoint step {policy.checkpoint.step} | {policy.cfg.env.name} ({env.backend}) | seed {seed}"
        f" | {episodes} episodes | return {summary['return_mean']:.2f} ± {summary['return_std']:.2f} (min "
        f"{summary['return_min']:.2f}, max {summary['return_max']:.2f}) | length {summary['episode_length_mean']:.0f}"
        f" | {out}")
    return summary
