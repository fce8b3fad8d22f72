"""Our PPO against Brax's PPO trainer (``brax.training.agents.ppo.train``) with matched settings, in one run.

Per env (Brax hopper and halfcheetah, generalized backend) and seed: 64 environments, rollouts of 32 vector steps
(Brax: ``unroll_length`` 32, ``batch_size`` 8 trajectories x ``num_minibatches`` 8 = one unroll per environment),
10 epochs of 8 minibatches of 256 environment steps, Adam 3e-4, gradient norm 0.5, gamma 0.99, GAE lambda 0.95,
clip 0.2, value coefficient 0.5, no entropy bonus, no value clipping, no KL stop, advantages normalised per
minibatch, running observation normalisation, policy and value MLPs 64-64 tanh, a Gaussian policy with a
state-independent log-std starting at 0 (Brax: ``distribution_type`` normal, ``noise_std_type`` log,
``init_noise_std`` 1), deterministic (mean-action) evaluation on 5 episodes, the last at the budget.
Unmatched: time limits (ours bootstraps from V(final observation); Brax's GAE masks truncated steps out, since its
``bootstrap_on_timeout`` needs an ``info['time_out']`` that brax.envs do not set); kernel initialisation (ours
orthogonal as SB3, Brax LeCun-uniform); shuffling (ours over environment steps, Brax over whole unrolls); Brax's
observation normaliser does not clip, ours clips normalised observations to +-10. Figures: env steps/s while
learning (compile and evaluation excluded) and the return of the last evaluation at the same budget; per env the
ratio ours / Brax of steps/s (target >= 1), the median of the ratios of the same interval of the two runs of a seed
(``steps_per_s_ratio_median_of_pairs``: the two runs take turns interval by interval, train_compare.take_turns) and
the difference of returns. Prints one JSON line.

    python benchmarks/bench_ppo.py [--steps 300000] [--envs hopper halfcheetah] [--seeds 0 1 2] [--frozen] [--evals 4]

--frozen sets both learning rates to 1e-12 and turns observation normalisation off (a changing normaliser would
change a frozen network's actions), so both policies stay at their initialisation and both trainers step
statistically the same states: the steps/s ratio then compares the trainers alone, not the states their policies
reach. Returns are meaningless then. (It was written to explain why Brax's rate climbed during learning runs; in
session 16 that climb turned out to be a second compilation in Brax's second epoch, caused by this benchmark's
stand-in for ``jax.device_put_replicated``, and the machine's swings, which fell on one side while the two runs
ran one after the other.)

--evals sets the number of evaluation intervals (default 4): each is one epoch of Brax's trainer and one chunk of
ours, so more of them show how each side's rate moves during a run and give more pairs to the median (session 16
ran 12). The budget is rounded up to whole evaluation intervals of whole rollouts (evals x 2048 steps), for both
sides.
"""

import functools
import json
import math
import sys
from pathlib import Path

import envs

sys.path.insert(0, str(Path(__file__).resolve().parent))
from measure import cpu_description  # noqa: E402
from train_compare import brax_ppo, compare, comparison_parser, ours, use_host_devices  # noqa: E402

NUM_ENVS, HORIZON, MINIBATCHES, EPOCHS, LR, GAMMA, LAMBDA, CLIP, EVALS = 64, 32, 8, 10, 3e-4, 0.99, 0.95, 0.2, 4
HIDDEN = (64, 64)


def ours_ppo(env_name: str, backend: str, steps: int, seed: int, lr: float = LR, normalize: bool = True,
             evals: int = EVALS, report=lambda: None) -> dict:
    return ours([
        f"env={env_name}", f"env.backend={backend}", f"num_envs={NUM_ENVS}", f"total_timesteps={steps}",
        f"eval.interval={steps // evals}", "eval.episodes=5", f"seed={seed}", "algo=ppo",
        f"algo.horizon={HORIZON}", f"algo.minibatch_size={NUM_ENVS * HORIZON // MINIBATCHES}",
        f"algo.epochs={EPOCHS}", f"algo.lr={lr}", f"algo.gamma={GAMMA}", f"algo.gae_lambda={LAMBDA}",
        f"algo.clip={CLIP}", "algo.entropy_coef=0.0", "algo.value_coef=0.5", "algo.max_grad_norm=0.5",
        "algo.target_kl=null", "algo.value_clip=null", f"algo.normalize_obs={str(normalize).lower()}",
        "algo.init_log_std=0.0",
        f"algo.hidden_sizes=[{','.join(map(str, HIDDEN))}]", "algo.activation=tanh",
    ], report)


def brax_matched(env_name: str, backend: str, steps: int, seed: int, lr: float = LR, normalize: bool = True,
                 evals: int = EVALS, report=lambda: None) -> dict:
    import flax.linen as nn
    from brax.training.agents.ppo import networks as ppo_networks

    network_factory = functools.partial(
        ppo_networks.make_ppo_networks, policy_hidden_layer_sizes=HIDDEN, value_hidden_layer_sizes=HIDDEN,
        activation=nn.tanh, distribution_type="normal", noise_std_type="log", init_noise_std=1.0,
    )
    return brax_ppo(
        env_name, backend, steps, report, num_envs=NUM_ENVS, unroll_length=HORIZON, batch_size=NUM_ENVS // MINIBATCHES,
        num_minibatches=MINIBATCHES, num_updates_per_batch=EPOCHS, learning_rate=lr, entropy_cost=0.0,
        discounting=GAMMA, gae_lambda=LAMBDA, clipping_epsilon=CLIP, vf_loss_coefficient=0.5, max_grad_norm=0.5,
        normalize_advantage=True, normalize_observations=normalize, reward_scaling=1.0,
        network_factory=network_factory, num_evals=evals + 1, num_eval_envs=5, deterministic_eval=True, seed=seed,
    )


def main():
    parser = comparison_parser(__doc__.split("\n")[0], default_steps=300_000)
    parser.add_argument("--frozen", action="store_true", help="lr 1e-12, no obs normalisation: policies stay at init")
    parser.add_argument("--evals", type=int, default=EVALS, help="evaluation intervals (Brax epochs, our chunks)")
    args = parser.parse_args()
    devices = use_host_devices(args.host_devices)
    lr = 1e-12 if args.frozen else LR
    envs.enable_compilation_cache()
    unit = args.evals * NUM_ENVS * HORIZON  # whole rollouts in every evaluation interval, on both sides
    steps = math.ceil(args.steps / unit) * unit
    result = {"benchmark": "ppo", "cpu": cpu_description(), "backend": args.backend, "num_envs": NUM_ENVS,
              "host_devices": devices,
              "horizon": HORIZON, "minibatches": MINIBATCHES, "epochs": EPOCHS, "hidden": list(HIDDEN), "steps": steps,
              "seeds": args.seeds, "evals": args.evals, "lr": lr, "normalize_obs": not args.frozen, "target_ratio": 1.0}
    normalize = not args.frozen
    result |= compare(
        args.envs, args.seeds,
        lambda env_name, seed, report: ours_ppo(env_name, args.backend, steps, seed, lr, normalize, args.evals, report),
        lambda env_name, seed, report: brax_matched(env_name, args.backend, steps, seed, lr, normalize, args.evals,
                                                     report),
    )
    print(json.dumps(result))


if __name__ == "__main__":
    main()
