"""End-to-end training throughput: our SusACER trainer against Brax's own SAC trainer, same settings, same run.

Brax hopper (generalized backend), 64 environments, one gradient step of batch 256 per vector step, MLPs 256-256,
replay 1e6, each side otherwise at its own defaults (ours: algo=susacer's embedded defaults; Brax: ``sac.train``'s).
Throughput is environment steps/s while learning, compilation and evaluation excluded (train_compare.py: our
chunks after the first, Brax's epochs after the first); the side that runs first alternates from seed to seed.
Prints one JSON line.

    PYTHONPATH=. python benchmarks/bench_train.py [--steps 300000] [--envs hopper] [--seeds 0] [--host-devices 1]

--host-devices 2 gives both sides two CPU devices: ours splits its physics, replay buffer and minibatches over
them (envs/sharding.py), Brax's trainer pmaps. Before session 10 this script ran one seed, one device, with Brax's
last epoch as its rate.
"""

import json
import sys
from pathlib import Path

import envs

sys.path.insert(0, str(Path(__file__).resolve().parent))
from train_compare import brax_sac, compare, comparison_parser, ours, use_host_devices  # noqa: E402

NUM_ENVS, BATCH, LEARNING_STARTS, EVALS = 64, 256, 10_240, 5


def ours_susacer(env_name: str, backend: str, steps: int, seed: int, report=lambda: None) -> dict:
    return ours([f"env={env_name}", f"env.backend={backend}", f"num_envs={NUM_ENVS}", f"total_timesteps={steps}",
                 f"seed={seed}", f"eval.interval={steps // EVALS}", f"algo.batch_size={BATCH}",
                 f"algo.updates_per_step={1 / NUM_ENVS}", f"algo.learning_starts={LEARNING_STARTS}"], report)


def brax_defaults(env_name: str, backend: str, steps: int, seed: int, report=lambda: None) -> dict:
    return brax_sac(env_name, backend, steps, report, num_envs=NUM_ENVS, num_eval_envs=5, batch_size=BATCH,
                    grad_updates_per_step=1, min_replay_size=LEARNING_STARTS, max_replay_size=1_000_000,
                    num_evals=EVALS + 1, seed=seed)  # Brax's first evaluation is at step 0


def main():
    parser = comparison_parser(__doc__.split("\n")[0], default_steps=300_000)
    parser.set_defaults(envs=["hopper"])
    args = parser.parse_args()
    devices = use_host_devices(args.host_devices)
    envs.enable_compilation_cache()
    result = {"benchmark": "train", "backend": args.backend, "num_envs": NUM_ENVS, "host_devices": devices,
              "batch": BATCH, "updates_per_vector_step": 1, "steps": args.steps, "seeds": args.seeds,
              "ours": "susacer", "brax": "sac", "target_ratio": 1.0}
    result |= compare(
        args.envs, args.seeds,
        lambda env_name, seed, report: ours_susacer(env_name, args.backend, args.steps, seed, report),
        lambda env_name, seed, report: brax_defaults(env_name, args.backend, args.steps, seed, report),
    )
    print(json.dumps(result))


if __name__ == "__main__":
    main()
