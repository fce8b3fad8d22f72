"""End-to-end training throughput: our SusACER trainer against Brax's own SAC trainer, same settings, same run.

Brax hopper (generalized backend), 64 environments, one gradient step of batch 256 per vector step, MLPs 256-256,
replay 1e6. Throughput is environment steps/s while learning, compilation and evaluation excluded: for us from the
chunks after learning started (metrics.csv), for Brax its own ``training/sps`` of the last epoch. Prints one JSON line.

    python benchmarks/bench_train.py [--steps 300000] [--env hopper] [--backend generalized]
"""

import argparse
import json
import sys
from pathlib import Path

import envs

sys.path.insert(0, str(Path(__file__).resolve().parent))
from train_compare import brax_sac, ours  # noqa: E402

NUM_ENVS, BATCH, LEARNING_STARTS = 64, 256, 10_240


def ours_susacer(env_name: str, backend: str, steps: int) -> dict:
    return ours([f"env={env_name}", f"env.backend={backend}", f"num_envs={NUM_ENVS}", f"total_timesteps={steps}",
                 f"eval.interval={steps // 5}", f"algo.batch_size={BATCH}", f"algo.updates_per_step={1 / NUM_ENVS}",
                 f"algo.learning_starts={LEARNING_STARTS}"])


def brax_defaults(env_name: str, backend: str, steps: int) -> dict:
    return brax_sac(env_name, backend, steps, num_envs=NUM_ENVS, num_eval_envs=5, batch_size=BATCH,
                    grad_updates_per_step=1, min_replay_size=LEARNING_STARTS, max_replay_size=1_000_000,
                    num_evals=5, seed=0)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=300_000)
    parser.add_argument("--env", default="hopper")
    parser.add_argument("--backend", default="generalized")
    args = parser.parse_args()
    envs.enable_compilation_cache()
    result_ours = ours_susacer(args.env, args.backend, args.steps)
    result_brax = brax_defaults(args.env, args.backend, args.steps)
    print(json.dumps({
        "benchmark": "train", "env": args.env, "backend": args.backend, "num_envs": NUM_ENVS, "batch": BATCH,
        "steps": args.steps, "susacer": result_ours, "brax_sac": result_brax,
        "ratio": result_ours["env_steps_per_s"] / result_brax["env_steps_per_s"], "target_ratio": 1.0,
    }))


if __name__ == "__main__":
    main()
