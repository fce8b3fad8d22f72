"""End-to-end training throughput: our SusACER trainer against Brax's own SAC trainer, same settings, same run.

Brax hopper (generalized backend), 64 environments, one gradient step of batch 256 per vector step, MLPs 256-256,
replay 1e6. Throughput is environment steps/s while learning, compilation and evaluation excluded: for us from the
chunks after learning started (metrics.csv), for Brax its own ``training/sps`` of the last epoch. Prints one JSON line.

    python benchmarks/bench_train.py [--steps 300000] [--env hopper] [--backend generalized]
"""

import argparse
import csv
import json
import tempfile
from pathlib import Path

import jax
from hydra import compose, initialize_config_dir

import envs
from susacer_jax.train import train

CONFIG_DIR = str(Path(__file__).resolve().parents[1] / "configs")
NUM_ENVS, BATCH, LEARNING_STARTS = 64, 256, 10_240


def ours(env_name: str, backend: str, steps: int) -> dict:
    overrides = [f"env={env_name}", f"env.backend={backend}", f"num_envs={NUM_ENVS}", f"total_timesteps={steps}",
                 f"eval.interval={steps // 5}", f"algo.batch_size={BATCH}", f"algo.updates_per_step={1 / NUM_ENVS}",
                 f"algo.learning_starts={LEARNING_STARTS}", "logger.progress=false"]
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("config", overrides=overrides)
    with tempfile.TemporaryDirectory() as run_dir:
        summary = train(cfg, run_dir, log=lambda *_: None)
        with open(Path(run_dir) / "metrics.csv") as f:
            rows = list(csv.DictReader(f))
    first, last = rows[1], rows[-1]  # rows[0] contains the warm-up without updates
    rate = (int(last["step"]) - int(first["step"])) / (float(last["train_s"]) - float(first["train_s"]))
    return {"env_steps_per_s": rate, "compile_s": summary["compile_s"], "final_return": summary["final_return"]}


def brax_sac(env_name: str, backend: str, steps: int) -> dict:
    from brax import envs as brax_envs
    from brax.training.agents.sac import train as sac

    if not hasattr(jax, "device_put_replicated"):
        # brax 0.14.2 calls this name, which jax 0.10 removed: the same placement, done with device_put.
        jax.device_put_replicated = lambda x, devices: jax.device_put(
            jax.tree.map(lambda y: jax.numpy.stack([y] * len(devices)), x), devices[0])
    progress = []
    sac.train(
        environment=brax_envs.get_environment(env_name, backend=backend),
        num_timesteps=steps, episode_length=1000, num_envs=NUM_ENVS, num_eval_envs=5, batch_size=BATCH,
        grad_updates_per_step=1, min_replay_size=LEARNING_STARTS, max_replay_size=1_000_000, num_evals=5,
        progress_fn=lambda step, metrics: progress.append((step, metrics)), seed=0,
    )
    last = progress[-1][1]
    return {"env_steps_per_s": float(last["training/sps"]), "final_return": float(last["eval/episode_reward"])}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=300_000)
    parser.add_argument("--env", default="hopper")
    parser.add_argument("--backend", default="generalized")
    args = parser.parse_args()
    envs.enable_compilation_cache()
    result_ours = ours(args.env, args.backend, args.steps)
    result_brax = brax_sac(args.env, args.backend, args.steps)
    print(json.dumps({
        "benchmark": "train", "env": args.env, "backend": args.backend, "num_envs": NUM_ENVS, "batch": BATCH,
        "steps": args.steps, "susacer": result_ours, "brax_sac": result_brax,
        "ratio": result_ours["env_steps_per_s"] / result_brax["env_steps_per_s"], "target_ratio": 1.0,
    }))


if __name__ == "__main__":
    main()
