"""Train any registered algorithm: ``python -m susacer_jax.train env=hopper algo=susacer num_envs=64 seed=0``.

The host loop is short: it compiles one training chunk (``eval.interval`` environment steps as one ``lax.scan``)
and one evaluator ahead of time, then alternates them, writing the run folder as it goes:
``config.yaml``, ``evaluations.csv`` (rewritten atomically after every evaluation), ``metrics.csv`` (training
diagnostics per chunk) and, at the end, ``summary.json``.
"""

import json
import logging
import math
import os
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import hydra
import jax
import jax.numpy as jnp
import numpy as np
from omegaconf import DictConfig, OmegaConf

import envs
from susacer_jax import metrics as metrics_lib
from susacer_jax.algos import lookup
from susacer_jax.config import ConfigError, plan_run
from susacer_jax.evaluation import make_evaluator
from susacer_jax.files import csv_text, write_atomic
from susacer_jax.replay import buffer_note

# How many times each jitted function was traced in this process (tests assert one compilation per run).
TRACE_COUNTS: Counter = Counter()

# No wall-clock column: two runs with the same seed write identical files (wall time goes to metrics.csv).
EVALUATION_COLUMNS = ("step", "return_mean", "return_std", "episode_length_mean", "return_min", "return_max")


class TrainingDiverged(RuntimeError):
    """A loss or a parameter became NaN or infinite; the message names the step and the quantity."""


def format_duration(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


class RunFolder:
    """The files of one run: config.yaml, evaluations.csv, metrics.csv, summary.json, each written atomically."""

    def __init__(self, path: str | os.PathLike, resolved_config: dict):
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        self.evaluations: list[dict] = []
        self.metrics: list[dict] = []
        write_atomic(self.path / "config.yaml", OmegaConf.to_yaml(OmegaConf.create(resolved_config)))

    def add_evaluation(self, step: int, returns, lengths) -> dict:
        """Record one evaluation (returns, lengths: [episodes]) and rewrite evaluations.csv."""
        returns = np.asarray(returns, np.float64)
        row = {
            "step": int(step),
            "return_mean": float(returns.mean()),
            "return_std": float(returns.std()),
            "episode_length_mean": float(np.mean(lengths)),
            "return_min": float(returns.min()),
            "return_max": float(returns.max()),
        }
        self.evaluations.append(row)
        write_atomic(self.path / "evaluations.csv", csv_text(EVALUATION_COLUMNS, self.evaluations))
        return row

    def add_metrics(self, step: int, metrics: dict[str, float], **timing: float) -> dict:
        """Record one chunk's training metrics (the dict the agent's ``train_chunk`` returns); rewrite metrics.csv."""
        metrics = dict(metrics)
        episodes = metrics.pop("finished_episodes")
        return_sum = metrics.pop("finished_return_sum")
        row = {"step": int(step), "train_return_mean": return_sum / episodes if episodes else math.nan,
               "train_episodes": int(episodes), **{k: round(v, 4) for k, v in timing.items()}, **metrics}
        self.metrics.append(row)
        write_atomic(self.path / "metrics.csv", csv_text(list(self.metrics[0]), self.metrics))
        return row

    def finish(self, **summary: Any) -> dict:
        """Write summary.json: final return and AULC of the evaluations so far, plus ``summary``."""
        steps = [r["step"] for r in self.evaluations]
        returns = [r["return_mean"] for r in self.evaluations]
        summary = {"final_return": metrics_lib.final_result(steps, returns),
                   "aulc": metrics_lib.aulc(steps, returns), **summary,
                   "num_evaluations": len(self.evaluations)}
        write_atomic(self.path / "summary.json", json.dumps(summary, indent=2) + "\n")
        return summary


def resolved_config(cfg: DictConfig, backend: str) -> dict:
    """The config as it ran: interpolations resolved and the env backend made explicit."""
    resolved = OmegaConf.to_container(cfg, resolve=True)
    resolved["env"]["backend"] = backend
    return resolved


def train(cfg: DictConfig, run_dir: str | os.PathLike, log=print) -> dict[str, Any]:
    """Run one training run described by ``cfg`` and write its run folder; returns the summary."""
    start = time.perf_counter()
    plan = plan_run(cfg)  # every config check, before building anything
    env_cfg = cfg.env
    train_env = envs.make(env_cfg.name, env_cfg.backend, cfg.num_envs, env_cfg.episode_length)
    eval_env = envs.make(env_cfg.name, env_cfg.backend, cfg.eval.episodes, env_cfg.episode_length)
    agent = lookup(plan.algo_name).make(train_env, plan.algo)
    folder = RunFolder(run_dir, resolved_config(cfg, train_env.backend))

    key = jax.random.PRNGKey(cfg.seed)
    init_key, eval_key = jax.random.split(key)

    def train_chunk(state):
        TRACE_COUNTS["train_chunk"] += 1
        return agent.train_chunk(state, plan.cycles_per_chunk)

    def evaluate(params, key):
        TRACE_COUNTS["evaluate"] += 1
        return make_evaluator(eval_env, agent.mean_action)(params, key)

    state = jax.jit(agent.init)(init_key, plan.hyper)
    compile_start = time.perf_counter()
    compiled_chunk = jax.jit(train_chunk, donate_argnums=0).lower(state).compile()
    compiled_eval = jax.jit(evaluate).lower(state.actor_params, eval_key).compile()
    compile_s = time.perf_counter() - compile_start

    replay_ratio = plan.algo.updates_per_cycle / (plan.algo.vector_steps_per_cycle * train_env.num_envs)
    log(
        f"susacer_jax | devices {jax.devices()} | env {train_env.name} ({train_env.backend}, obs "
        f"{train_env.obs_size}, act {train_env.action_size}) | algo {cfg.algo.name} | num_envs {train_env.num_envs}"
        f" | {plan.env_steps} env steps | replay ratio {replay_ratio:g} updates/env step "
        f"({plan.algo.updates_per_cycle} per {plan.algo.vector_steps_per_cycle} vector steps) | "
        + buffer_note(state)
        + f"compile {compile_s:.1f} s | run dir {folder.path}"
    )

    train_s = eval_s = 0.0

    def run_evaluation(index: int, step: int) -> dict:
        nonlocal eval_s
        eval_start = time.perf_counter()
        result = jax.device_get(compiled_eval(state.actor_params, jax.random.fold_in(eval_key, index)))
        eval_s += time.perf_counter() - eval_start
        return folder.add_evaluation(step, result.returns, result.lengths)

    last_eval = run_evaluation(0, 0)
    for chunk in range(1, plan.num_chunks + 1):
        chunk_start = time.perf_counter()
        state, metrics = compiled_chunk(state)
        metrics = {k: float(v) for k, v in jax.device_get(metrics).items()}
        train_s += time.perf_counter() - chunk_start
        step = chunk * plan.steps_per_chunk
        check_finite(metrics, step)
        folder.add_metrics(step, metrics, wall_s=time.perf_counter() - start, train_s=train_s)
        last_eval = run_evaluation(chunk, step)
        if cfg.logger.progress:
            steps_per_s = step / train_s
            eta = (plan.env_steps - step) * (time.perf_counter() - start - compile_s) / step
            log(
                f"step {step:>9d}/{plan.env_steps} | {steps_per_s:8.0f} steps/s | ETA {format_duration(eta)} | "
                f"eval {last_eval['return_mean']:9.2f} ± {last_eval['return_std']:.2f} "
                f"(len {last_eval['episode_length_mean']:.0f}) | "
                + (f"E {metrics['expected_hold']:.2f} | " if "expected_hold" in metrics else "")
                + f"updates {int(jax.device_get(state.updates))}"
            )

    summary = folder.finish(
        env_steps=plan.env_steps,
        updates=int(jax.device_get(state.updates)),
        wall_s=time.perf_counter() - start,
        compile_s=compile_s,
        train_s=train_s,
        eval_s=eval_s,
        env_steps_per_s=plan.env_steps / train_s,
    )
    log(f"done | final return {summary['final_return']:.2f} | AULC {summary['aulc']:.2f} | "
        f"{summary['env_steps_per_s']:.0f} env steps/s | wall {format_duration(summary['wall_s'])}")
    return summary


def check_finite(metrics: dict[str, float], step: int) -> None:
    if not metrics.pop("params_finite"):
        raise TrainingDiverged(f"training diverged at step {step}: a network parameter is NaN or infinite")
    for name, value in metrics.items():
        if name not in ("finished_return_sum",) and not math.isfinite(value):
            raise TrainingDiverged(f"training diverged at step {step}: {name} = {value}")


@hydra.main(config_path="../configs", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig

    logging.getLogger("jax").setLevel(logging.WARNING)  # Hydra sets the root logger to INFO
    envs.enable_compilation_cache()
    try:
        train(cfg, HydraConfig.get().runtime.output_dir)
    except (ConfigError, ValueError, TrainingDiverged) as error:
        if isinstance(error, ValueError) and not isinstance(error, ConfigError) and "env." not in str(error):
            raise
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    jnp.zeros(())  # initialise the backend before Hydra changes anything about the process
    main()
