"""Re-evaluate a run's policy: ``python -m susacer_jax.evaluate RUN_DIR [episodes=10] [checkpoint=STEP]
[env.backend=B] [seed=S]``.

Loads the actor of the newest valid checkpoint (or the one at env step ``checkpoint``), runs ``episodes``
mean-action episodes on ``env.backend`` (any backend of the run's env; the run's own by default), prints one
line and writes ``RUN_DIR/evaluate/step_<S>-<backend>-seed<seed>-<N>ep.json``. With the run's seed, backend and
episode count it draws the same episodes as the run's evaluation at that step, so it reproduces that row of
evaluations.csv.
"""

import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from susacer_jax.checkpoint import CheckpointError
from susacer_jax.config import ConfigError

OPTIONS = ("episodes", "checkpoint", "env.backend", "seed")


def parse_args(argv: Sequence[str], options: Sequence[str], usage: str) -> tuple[Path, dict[str, str]]:
    """``RUN_DIR key=value ...`` -> (run folder, {key: value}); ConfigError names an unknown key."""
    positional = [a for a in argv if "=" not in a]
    if len(positional) != 1:
        raise ConfigError(f"usage: {usage}")
    values = {}
    for arg in argv:
        if "=" in arg:
            key, value = arg.split("=", 1)
            if key not in options:
                raise ConfigError(f"{key} is not an option; the options are: {', '.join(options)}")
            values[key] = value
    return Path(positional[0]), values


def _int_option(values: dict[str, str], key: str, low: int) -> int | None:
    if key not in values:
        return None
    try:
        value = int(values[key])
    except ValueError:
        value = None
    if value is None or value < low:
        raise ConfigError(f"{key}={values[key]!r} must be an integer >= {low}")
    return value


class Policy(NamedTuple):
    """A run's trained actor, loaded for acting on one backend."""

    cfg: Any  # the run's config (OmegaConf), with env.backend as asked
    checkpoint: Any  # susacer_jax.checkpoint.Checkpoint
    env: Any  # envs.VecEnv with num_envs environments of the asked backend
    agent: Any  # the run's agent, built on env (for mean_action)
    actor_params: Any


def load_policy(run_dir: Path, step: int | None = None, backend: str | None = None, num_envs: int = 1,
                log=print) -> Policy:
    """The actor of the run in ``run_dir`` at checkpoint ``step`` (None: newest valid), on ``backend``."""
    import jax
    from omegaconf import OmegaConf

    import envs
    from susacer_jax import checkpoint
    from susacer_jax.config import plan_run
    from susacer_jax.train import build_agent

    if not (run_dir / "config.yaml").is_file():
        raise ConfigError(f"{run_dir} is not a run folder (it has no config.yaml)")
    cfg = OmegaConf.load(run_dir / "config.yaml")
    if backend is not None:
        cfg.env.backend = backend
    plan = plan_run(cfg)
    ckpt = checkpoint.latest_valid(run_dir, log, step=step)
    if ckpt is None:
        raise CheckpointError(f"{run_dir} has no valid checkpoint (was it run with checkpoint.every=0?)")
    env = envs.make(cfg.env.name, cfg.env.backend, num_envs, cfg.env.episode_length)
    agent = build_agent(plan, env)
    like = jax.eval_shape(agent.init, jax.random.PRNGKey(0), plan.hyper).actor_params
    return Policy(cfg, ckpt, env, agent, checkpoint.restore_actor(ckpt, like))


def evaluate_run(run_dir: str | Path, episodes: int | None = None, step: int | None = None,
                 backend: str | None = None, seed: int | None = None, log=print) -> dict:
    """Evaluate a run's checkpoint; returns (and writes) the result: returns, lengths and their statistics."""
    import jax
    from omegaconf import OmegaConf

    from susacer_jax.evaluation import make_evaluator
    from susacer_jax.files import write_atomic
    from susacer_jax.train import evaluation_key, run_keys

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
    }
    out = run_dir / "evaluate" / f"step_{policy.checkpoint.step}-{env.backend}-seed{seed}-{episodes}ep.json"
    out.parent.mkdir(exist_ok=True)
    write_atomic(out, json.dumps(summary, indent=2) + "\n")
    log(f"{run_dir} | checkpoint step {policy.checkpoint.step} | {policy.cfg.env.name} ({env.backend}) | seed {seed}"
        f" | {episodes} episodes | return {summary['return_mean']:.2f} ± {summary['return_std']:.2f} (min "
        f"{summary['return_min']:.2f}, max {summary['return_max']:.2f}) | length {summary['episode_length_mean']:.0f}"
        f" | {out}")
    return summary


def run_cli(argv: Sequence[str], run) -> int:
    """Run ``run()`` as a command: one ``error: ...`` line and exit code 2 on bad input."""
    import envs

    envs.enable_compilation_cache()
    try:
        run()
    except (ConfigError, CheckpointError, ValueError) as error:
        if type(error) is ValueError and "env." not in str(error):
            raise
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)

    def run():
        run_dir, values = parse_args(argv, OPTIONS, "python -m susacer_jax.evaluate RUN_DIR [episodes=N] "
                                                    "[checkpoint=STEP] [env.backend=B] [seed=S]")
        evaluate_run(run_dir, episodes=_int_option(values, "episodes", 1), step=_int_option(values, "checkpoint", 0),
                     backend=values.get("env.backend"), seed=_int_option(values, "seed", 0))

    return run_cli(argv, run)


if __name__ == "__main__":
    sys.exit(main())
