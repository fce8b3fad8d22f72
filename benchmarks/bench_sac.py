"""Our SAC against Brax's SAC trainer (``brax.training.agents.sac.train``) with matched settings, in one run.

Per env (Brax hopper and halfcheetah, generalized backend) and seed: 64 environments, one gradient step of batch
256 per vector step, learning after 10240 steps, replay 1e6, MLPs 256-256 ReLU with LeCun-uniform kernels, Adam
3e-4 for actor, critics and temperature, gamma 0.99, tau 0.005, reward scale 1, initial temperature 1, target
entropy -action_dim / 2 (Brax's fixed choice; ours defaults to -action_dim and is set to match), evaluation with the
mean action on 5 episodes, the last at the budget. Unmatched: Brax's actor std is softplus(x) + 0.001, ours
exp(clip(log_std, -5, 2)). Figures: env steps/s while learning (compile and evaluation excluded) and the return of
the last evaluation at the same budget; per env the ratios ours / Brax (steps/s target >= 1; also the median of the
ratios of the same interval of the two runs of a seed, which take turns interval by interval: train_compare.py).
Prints one JSON line.

    PYTHONPATH=. python benchmarks/bench_sac.py [--steps 200000] [--envs hopper halfcheetah] [--seeds 0 1 2]
                                                [--evals 5] [--host-devices N]

(PYTHONPATH=. makes the script import this checkout rather than another editable install.) Measured here at 2e5
steps, seeds 0-2 on a quiet machine (benchmarks/results/bench_sac.json): the three-seed run took 30 minutes.
"""

import json
import sys
from pathlib import Path

import envs

sys.path.insert(0, str(Path(__file__).resolve().parent))
from measure import cpu_description  # noqa: E402
from train_compare import brax_sac, compare, comparison_parser, ours, use_host_devices  # noqa: E402

NUM_ENVS, BATCH, LEARNING_STARTS, LR, GAMMA, TAU, EVALS = 64, 256, 10_240, 3e-4, 0.99, 0.005, 5
ACTION_SIZE = {"hopper": 3, "halfcheetah": 6}


def ours_sac(env_name: str, backend: str, steps: int, seed: int, algo: str, evals: int = EVALS,
             report=lambda: None) -> dict:
    return ours([
        f"env={env_name}", f"env.backend={backend}", f"num_envs={NUM_ENVS}", f"total_timesteps={steps}",
        f"eval.interval={steps // evals}", "eval.episodes=5", f"seed={seed}", f"algo={algo}",
        f"algo.batch_size={BATCH}", f"algo.updates_per_step={1 / NUM_ENVS}", f"algo.learning_starts={LEARNING_STARTS}",
        f"algo.actor_lr={LR}", f"algo.critic_lr={LR}", f"algo.alpha_lr={LR}", f"algo.gamma={GAMMA}", f"algo.tau={TAU}",
        "algo.reward_scale=1.0", "algo.init_alpha=1.0", f"algo.target_entropy={-0.5 * ACTION_SIZE[env_name]}",
        "algo.hidden_sizes=[256,256]", "algo.activation=relu",
    ], report)


def brax_matched(env_name: str, backend: str, steps: int, seed: int, evals: int = EVALS,
                 report=lambda: None) -> dict:
    return brax_sac(env_name, backend, steps, report, num_envs=NUM_ENVS, num_eval_envs=5, batch_size=BATCH,
                    grad_updates_per_step=1, min_replay_size=LEARNING_STARTS, max_replay_size=1_000_000,
                    learning_rate=LR, discounting=GAMMA, tau=TAU, reward_scaling=1.0, deterministic_eval=True,
                    num_evals=evals + 1, seed=seed)


def main():
    parser = comparison_parser(__doc__.split("\n")[0], default_steps=200_000)
    parser.add_argument("--algo", default="sac", choices=["sac", "sussac"])
    parser.add_argument("--evals", type=int, default=EVALS, help="evaluation intervals (Brax epochs, our chunks)")
    args = parser.parse_args()
    devices = use_host_devices(args.host_devices)
    envs.enable_compilation_cache()
    result = {"benchmark": "sac", "cpu": cpu_description(), "backend": args.backend, "num_envs": NUM_ENVS,
              "host_devices": devices, "batch": BATCH, "evals": args.evals,
              "updates_per_vector_step": 1, "steps": args.steps, "seeds": args.seeds, "algo": args.algo,
              "target_ratio": 1.0}
    result |= compare(
        args.envs, args.seeds,
        lambda env_name, seed, report: ours_sac(env_name, args.backend, args.steps, seed, args.algo, args.evals,
                                                report),
        lambda env_name, seed, report: brax_matched(env_name, args.backend, args.steps, seed, args.evals, report),
    )
    print(json.dumps(result))


if __name__ == "__main__":
    main()
