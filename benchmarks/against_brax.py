"""Our trainers against Brax's own (``brax.training.agents.ppo`` / ``sac``) on Brax's envs, same budget, one run.

Per env (Brax hopper and halfcheetah, generalized backend, 64 environments) and seed, our trainer and Brax's run
by turns, interval by interval (``measure.take_turns``): each runs in its own thread to its next progress report
(after each evaluation), then waits while the other runs to its next one, so that our chunk k and Brax's epoch k
run one after the other on the same stretch of the machine, never at once. The side that starts first alternates
from seed to seed (ours first for the 1st, 3rd, ... seed): a run's rate depends on when it runs, so a fixed order
could favour one side.

``--algo`` picks the comparison:

- ``ppo``: our PPO against Brax's PPO with matched settings: rollouts of 32 vector steps (Brax: ``unroll_length``
  32, ``batch_size`` 8 trajectories x ``num_minibatches`` 8 = one unroll per environment), 10 epochs of 8
  minibatches of 256 environment steps, Adam 3e-4, gradient norm 0.5, gamma 0.99, GAE lambda 0.95, clip 0.2, value
  coefficient 0.5, no entropy bonus, no value clipping, no KL stop, advantages normalised per minibatch, running
  observation normalisation, policy and value MLPs 64-64 tanh, a Gaussian policy with a state-independent log-std
  starting at 0 (Brax: ``distribution_type`` normal, ``noise_std_type`` log, ``init_noise_std`` 1). Unmatched: time
  limits (ours bootstraps from V(final observation); Brax's GAE masks truncated steps out, since its
  ``bootstrap_on_timeout`` needs an ``info['time_out']`` that brax.envs do not set); kernel initialisation (ours
  orthogonal as SB3, Brax LeCun-uniform); shuffling (ours over environment steps, Brax over whole unrolls); Brax's
  observation normaliser does not clip, ours clips normalised observations to +-10. The budget is rounded up to
  whole evaluation intervals of whole rollouts (evals x 2048 steps), for both sides.
  ``--frozen`` sets both learning rates to 1e-12 and turns observation normalisation off (a changing normaliser
  would change a frozen network's actions), so both policies stay at their initialisation and both trainers step
  statistically the same states: the steps/s ratio then compares the trainers alone, not the states their
  policies reach. Returns are meaningless then.
- ``sac`` (or ``sussac``): our SAC (SusSAC) against Brax's SAC with matched settings: one gradient step of batch
  256 per vector step, learning after 10240 steps, replay 1e6, MLPs 256-256 ReLU with LeCun-uniform kernels, Adam
  3e-4 for actor, critics and temperature, gamma 0.99, tau 0.005, reward scale 1, initial temperature 1, target
  entropy -action_dim / 2 (Brax's fixed choice; ours defaults to -action_dim and is set to match). Unmatched:
  Brax's actor std is softplus(x) + 0.001, ours exp(clip(log_std, -5, 2)).
- ``susacer``: SusACER at its embedded defaults against Brax's SAC at its defaults (hopper by default), both with
  one gradient step of batch 256 per vector step, MLPs 256-256, replay 1e6.

Evaluation: the mean action on 5 episodes, the last at the budget. Figures, per env: env steps/s while learning,
compilation and evaluation excluded (ours: the chunks after the first, which holds the warm-up without updates;
Brax: its epochs after the first, its own ``training/sps``, the first holding its compilation); the final return
of both; the ratio ours / Brax of the rates (target >= 1); ``steps_per_s_ratio_median_of_pairs``, the median over
every seed's intervals 2 to N of ours / Brax in the same interval, the figure least disturbed by the machine's
swings; and the difference of the mean final returns. Prints one JSON line.

    PYTHONPATH=. python benchmarks/against_brax.py --algo ppo|sac|sussac|susacer [--steps N] [--envs hopper ...]
        [--seeds 0 1 2] [--evals N] [--backend generalized] [--host-devices N] [--frozen]

(PYTHONPATH=. makes the script import this checkout rather than another editable install.) ``--host-devices 2``
gives both sides two CPU devices: ours splits its environments, replay and minibatches over them
(envs/sharding.py), Brax's trainers pmap. ``--evals`` sets the number of evaluation intervals: each is one epoch
of Brax's trainer and one chunk of ours, so more of them show how each side's rate moves during a run and give
more pairs to the median.
"""

import argparse
import csv
import functools
import json
import math
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import jax
import numpy as np
from hydra import compose, initialize_config_dir
from measure import import_brax, provenance, take_turns, use_host_devices

import envs
from susacer_jax.paths import config_dir
from susacer_jax.run.loop import train

CONFIG_DIR = str(config_dir())
NUM_ENVS = 64
ALGOS = ("ppo", "sac", "sussac", "susacer")
# --steps, --envs and --evals when not given
DEFAULTS = {"ppo": (300_000, ["hopper", "halfcheetah"], 4), "sac": (200_000, ["hopper", "halfcheetah"], 5),
            "sussac": (200_000, ["hopper", "halfcheetah"], 5), "susacer": (300_000, ["hopper"], 5)}


# --- the two trainers ---------------------------------------------------------------------------------------------


def ours(overrides: list[str], report: Callable[[], None] = lambda: None) -> dict:
    """Train with these config overrides (``logger.progress=false`` added); env steps/s over the chunks after the
    first (which holds the warm-up without updates), compile time and the final evaluation's return. ``report()``
    is called after every evaluation (outside the timed part of the loop)."""
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("config", overrides=[*overrides, "logger.progress=false"])
    with tempfile.TemporaryDirectory() as run_dir:
        summary = train(cfg, run_dir, log=lambda *_: None, progress_fn=lambda step, row: report())
        with open(Path(run_dir) / "metrics.csv") as f:
            rows = list(csv.DictReader(f))
        with open(Path(run_dir) / "evaluations.csv") as f:
            curve = [(int(r["step"]), float(r["return_mean"])) for r in csv.DictReader(f)]
    # rows[0] is the end of the first chunk: the rate runs from there to the end, leaving out one chunk as Brax's
    # side leaves out one epoch.
    first, last = rows[0], rows[-1]
    span = float(last["train_s"]) - (float(first["train_s"]) if len(rows) > 1 else 0.0)
    steps = int(last["step"]) - (int(first["step"]) if len(rows) > 1 else 0)
    marks = [(0, 0.0)] + [(int(r["step"]), float(r["train_s"])) for r in rows]
    by_interval = [(s1, (s1 - s0) / (t1 - t0)) for (s0, t0), (s1, t1) in zip(marks, marks[1:], strict=False)]
    return {"env_steps_per_s": steps / span, "compile_s": summary["compile_s"],
            "final_return": summary["final_return"], "curve": curve, "steps_per_s_by_interval": by_interval}


def brax_sac(env_name: str, backend: str, steps: int, report: Callable[[], None] = lambda: None,
             **settings) -> dict:
    """Brax's ``agents.sac.train`` on ``brax.envs.get_environment(env_name, backend)`` for ``steps`` environment
    steps; ``settings`` go to ``sac.train`` (episode_length 1000 and one progress report per evaluation added).
    ``report()`` is called at each of Brax's progress reports (outside its timed epochs)."""
    from brax.training.agents.sac import train as sac

    return _brax_run(sac.train, env_name, backend, steps, report, **settings)


def brax_ppo(env_name: str, backend: str, steps: int, report: Callable[[], None] = lambda: None,
             **settings) -> dict:
    """Brax's ``agents.ppo.train``, as :func:`brax_sac`."""
    from brax.training.agents.ppo import train as ppo

    return _brax_run(ppo.train, env_name, backend, steps, report, **settings)


def _brax_run(brax_train, env_name: str, backend: str, steps: int, report: Callable[[], None], **settings) -> dict:
    from brax import envs as brax_envs

    stand_in_device_put_replicated(brax_train)
    progress = []

    def progress_fn(step, metrics):
        progress.append((step, metrics))
        report()

    brax_train(
        environment=brax_envs.get_environment(env_name, backend=backend), num_timesteps=steps,
        episode_length=1000, progress_fn=progress_fn, **settings,
    )
    last = progress[-1][1]
    sps = [float(m["training/sps"]) for _, m in progress if "training/sps" in m]
    # Like ours: the rate over the epochs after the first (which holds Brax's compilation). Every epoch has the
    # same number of steps, so the rate over them is the harmonic mean of their rates. (Brax's last epoch alone
    # would favour Brax whenever it speeds up during a run.)
    later = sps[1:] or sps
    return {"env_steps_per_s": len(later) / sum(1 / rate for rate in later),
            "final_return": float(last["eval/episode_reward"]),
            "curve": [(int(step), float(m["eval/episode_reward"])) for step, m in progress],
            # Brax's first epoch includes its compilation; its later epochs are comparable with our chunks.
            "steps_per_s_by_interval": [(int(step), float(m["training/sps"])) for step, m in progress
                                        if "training/sps" in m]}


def stand_in_device_put_replicated(brax_train) -> None:
    """Give jax the ``device_put_replicated`` that Brax's trainer ``brax_train`` calls (see below)."""
    current = getattr(jax, "device_put_replicated", None)
    if current is None or getattr(current, "stand_in", False):
        # brax 0.14.2 calls this name, which jax 0.10 removed: the same placement, a leading axis of one copy per
        # device, placed as jax.pmap places its outputs (a mesh whose one axis is named after this trainer's pmap
        # axis; set again for every run, as the trainer may differ). With a mesh axis of another name, Brax's
        # first call of its training epoch takes these arrays with another sharding than its later calls, and its
        # second epoch compiles the epoch again, inside a timed epoch (docs/benchmarks.md says which stored
        # figures hold that compilation).
        axis_name = sys.modules[brax_train.__module__]._PMAP_AXIS_NAME

        def device_put_replicated(x, devices):
            stacked = jax.tree.map(lambda y: np.stack([np.asarray(y)] * len(devices)), x)
            return jax.pmap(lambda tree: tree, axis_name=axis_name, devices=devices)(stacked)

        device_put_replicated.stand_in = True
        jax.device_put_replicated = device_put_replicated


# --- side by side -------------------------------------------------------------------------------------------------


def summarize(runs: dict[str, list[dict]]) -> dict:
    """Per side ("ours", "brax": one result per seed): mean env steps/s, final return mean/std, the curves; plus
    the steps/s ratio ours / Brax and the difference of the mean final returns.

    Also the seed-mean steps/s of every evaluation interval and their ratio ours / Brax interval by interval, which
    show how each side's rate moves during a run (Brax's first interval holds its compilation), and
    ``steps_per_s_ratio_median_of_pairs``: the median, over every seed's intervals 2 to N, of ours / Brax in the
    same interval. The two runs of a seed take turns (take_turns), so the two figures of a pair were measured one
    right after the other: this ratio is the least disturbed by the machine's swings, which can move a whole
    interval's rate by a third."""
    row = {}
    for side, side_runs in runs.items():
        finals = [r["final_return"] for r in side_runs]
        row[side] = {"env_steps_per_s": float(np.mean([r["env_steps_per_s"] for r in side_runs])),
                     "final_return_mean": float(np.mean(finals)), "final_return_std": float(np.std(finals)),
                     "final_returns": finals, "curves": [r["curve"] for r in side_runs],
                     "steps_per_s_by_interval": np.mean(
                         [[rate for _, rate in r["steps_per_s_by_interval"]] for r in side_runs], axis=0).tolist()}
    row["ours"]["compile_s"] = [r["compile_s"] for r in runs["ours"]]
    row["steps_per_s_ratio"] = row["ours"]["env_steps_per_s"] / row["brax"]["env_steps_per_s"]
    pairs = zip(row["ours"]["steps_per_s_by_interval"], row["brax"]["steps_per_s_by_interval"], strict=True)
    row["steps_per_s_ratio_by_interval"] = [ours / brax for ours, brax in pairs]
    pair_ratios = []
    for ours_run, brax_run in zip(runs["ours"], runs["brax"], strict=True):
        rates = zip(ours_run["steps_per_s_by_interval"], brax_run["steps_per_s_by_interval"], strict=True)
        pair_ratios += [ours_rate / brax_rate for (_, ours_rate), (_, brax_rate) in list(rates)[1:]]
    row["steps_per_s_ratio_pairs"] = pair_ratios  # seed by seed, intervals 2 to N
    row["steps_per_s_ratio_median_of_pairs"] = float(np.median(pair_ratios)) if pair_ratios else float("nan")
    row["return_difference"] = row["ours"]["final_return_mean"] - row["brax"]["final_return_mean"]
    return row


def compare(env_names: list[str], seeds: list[int], run_ours, run_brax) -> dict:
    """Per env, every seed on both sides (``run_ours(env_name, seed, report)`` / ``run_brax(env_name, seed,
    report)``), the two runs of a seed taking turns interval by interval (``measure.take_turns``), then
    :func:`summarize`: {env_name: row}, each row with the side that started first per seed ("first"). The side
    that starts first alternates from seed to seed (ours first for the 1st, 3rd, ... seed)."""
    runners = {"ours": run_ours, "brax": run_brax}
    result = {}
    for env_name in env_names:
        runs = {"ours": [], "brax": []}
        first = []
        for index, seed in enumerate(seeds):
            order = ("ours", "brax") if index % 2 == 0 else ("brax", "ours")
            pair = take_turns({side: functools.partial(runners[side], env_name, seed) for side in order})
            for side in order:
                runs[side].append(pair[side])
            first.append(order[0])
        result[env_name] = summarize(runs) | {"first": first}
    return result


# --- --algo ppo ---------------------------------------------------------------------------------------------------

PPO_HORIZON, PPO_MINIBATCHES, PPO_EPOCHS, PPO_LR, GAMMA, PPO_LAMBDA, PPO_CLIP = 32, 8, 10, 3e-4, 0.99, 0.95, 0.2
PPO_HIDDEN = (64, 64)


def ours_ppo(env_name: str, backend: str, steps: int, seed: int, lr: float, normalize: bool, evals: int,
             report=lambda: None) -> dict:
    return ours([
        f"env={env_name}", f"env.backend={backend}", f"num_envs={NUM_ENVS}", f"total_timesteps={steps}",
        f"eval.interval={steps // evals}", "eval.episodes=5", f"seed={seed}", "algo=ppo",
        f"algo.horizon={PPO_HORIZON}", f"algo.minibatch_size={NUM_ENVS * PPO_HORIZON // PPO_MINIBATCHES}",
        f"algo.epochs={PPO_EPOCHS}", f"algo.lr={lr}", f"algo.gamma={GAMMA}", f"algo.gae_lambda={PPO_LAMBDA}",
        f"algo.clip={PPO_CLIP}", "algo.entropy_coef=0.0", "algo.value_coef=0.5", "algo.max_grad_norm=0.5",
        "algo.target_kl=null", "algo.lr_schedule=constant", "algo.value_clip=null",
        f"algo.normalize_obs={str(normalize).lower()}", "algo.init_log_std=0.0",
        f"algo.hidden_sizes=[{','.join(map(str, PPO_HIDDEN))}]", "algo.activation=tanh",
    ], report)


def brax_ppo_matched(env_name: str, backend: str, steps: int, seed: int, lr: float, normalize: bool, evals: int,
                     report=lambda: None) -> dict:
    import flax.linen as nn
    from brax.training.agents.ppo import networks as ppo_networks

    network_factory = functools.partial(
        ppo_networks.make_ppo_networks, policy_hidden_layer_sizes=PPO_HIDDEN, value_hidden_layer_sizes=PPO_HIDDEN,
        activation=nn.tanh, distribution_type="normal", noise_std_type="log", init_noise_std=1.0,
    )
    return brax_ppo(
        env_name, backend, steps, report, num_envs=NUM_ENVS, unroll_length=PPO_HORIZON,
        batch_size=NUM_ENVS // PPO_MINIBATCHES, num_minibatches=PPO_MINIBATCHES, num_updates_per_batch=PPO_EPOCHS,
        learning_rate=lr, entropy_cost=0.0, discounting=GAMMA, gae_lambda=PPO_LAMBDA, clipping_epsilon=PPO_CLIP,
        vf_loss_coefficient=0.5, max_grad_norm=0.5, normalize_advantage=True, normalize_observations=normalize,
        reward_scaling=1.0, network_factory=network_factory, num_evals=evals + 1, num_eval_envs=5,
        deterministic_eval=True, seed=seed,
    )


def run_ppo(args) -> dict:
    lr = 1e-12 if args.frozen else PPO_LR
    normalize = not args.frozen
    unit = args.evals * NUM_ENVS * PPO_HORIZON  # whole rollouts in every evaluation interval, on both sides
    steps = math.ceil(args.steps / unit) * unit
    result = {"benchmark": "ppo", "algo": "ppo", **provenance(), "backend": args.backend, "num_envs": NUM_ENVS,
              "host_devices": args.devices, "horizon": PPO_HORIZON, "minibatches": PPO_MINIBATCHES,
              "epochs": PPO_EPOCHS, "hidden": list(PPO_HIDDEN), "steps": steps, "seeds": args.seeds,
              "evals": args.evals, "lr": lr, "normalize_obs": normalize, "target_ratio": 1.0}
    return result | compare(
        args.envs, args.seeds,
        lambda env_name, seed, report: ours_ppo(env_name, args.backend, steps, seed, lr, normalize, args.evals,
                                                report),
        lambda env_name, seed, report: brax_ppo_matched(env_name, args.backend, steps, seed, lr, normalize,
                                                        args.evals, report),
    )


# --- --algo sac / sussac / susacer --------------------------------------------------------------------------------

SAC_BATCH, SAC_LEARNING_STARTS, SAC_LR, SAC_TAU = 256, 10_240, 3e-4, 0.005
ACTION_SIZE = {"hopper": 3, "halfcheetah": 6}


def ours_sac(env_name: str, backend: str, steps: int, seed: int, algo: str, evals: int,
             report=lambda: None) -> dict:
    return ours([
        f"env={env_name}", f"env.backend={backend}", f"num_envs={NUM_ENVS}", f"total_timesteps={steps}",
        f"eval.interval={steps // evals}", "eval.episodes=5", f"seed={seed}", f"algo={algo}",
        f"algo.batch_size={SAC_BATCH}", f"algo.updates_per_step={1 / NUM_ENVS}",
        f"algo.learning_starts={SAC_LEARNING_STARTS}", f"algo.actor_lr={SAC_LR}", f"algo.critic_lr={SAC_LR}",
        f"algo.alpha_lr={SAC_LR}", f"algo.gamma={GAMMA}", f"algo.tau={SAC_TAU}", "algo.reward_scale=1.0",
        "algo.init_alpha=1.0", f"algo.target_entropy={-0.5 * ACTION_SIZE[env_name]}",
        "algo.hidden_sizes=[256,256]", "algo.activation=relu",
    ], report)


def brax_sac_matched(env_name: str, backend: str, steps: int, seed: int, evals: int, report=lambda: None) -> dict:
    return brax_sac(env_name, backend, steps, report, num_envs=NUM_ENVS, num_eval_envs=5, batch_size=SAC_BATCH,
                    grad_updates_per_step=1, min_replay_size=SAC_LEARNING_STARTS, max_replay_size=1_000_000,
                    learning_rate=SAC_LR, discounting=GAMMA, tau=SAC_TAU, reward_scaling=1.0,
                    deterministic_eval=True, num_evals=evals + 1, seed=seed)


def run_sac(args) -> dict:
    result = {"benchmark": "sac", **provenance(), "backend": args.backend, "num_envs": NUM_ENVS,
              "host_devices": args.devices, "batch": SAC_BATCH, "evals": args.evals, "updates_per_vector_step": 1,
              "steps": args.steps, "seeds": args.seeds, "algo": args.algo, "target_ratio": 1.0}
    return result | compare(
        args.envs, args.seeds,
        lambda env_name, seed, report: ours_sac(env_name, args.backend, args.steps, seed, args.algo, args.evals,
                                                report),
        lambda env_name, seed, report: brax_sac_matched(env_name, args.backend, args.steps, seed, args.evals,
                                                        report),
    )


def ours_susacer(env_name: str, backend: str, steps: int, seed: int, evals: int, report=lambda: None) -> dict:
    return ours([f"env={env_name}", f"env.backend={backend}", f"num_envs={NUM_ENVS}", f"total_timesteps={steps}",
                 f"seed={seed}", f"eval.interval={steps // evals}", f"algo.batch_size={SAC_BATCH}",
                 f"algo.updates_per_step={1 / NUM_ENVS}", f"algo.learning_starts={SAC_LEARNING_STARTS}"], report)


def brax_sac_defaults(env_name: str, backend: str, steps: int, seed: int, evals: int, report=lambda: None) -> dict:
    return brax_sac(env_name, backend, steps, report, num_envs=NUM_ENVS, num_eval_envs=5, batch_size=SAC_BATCH,
                    grad_updates_per_step=1, min_replay_size=SAC_LEARNING_STARTS, max_replay_size=1_000_000,
                    num_evals=evals + 1, seed=seed)  # Brax's first evaluation is at step 0


def run_susacer(args) -> dict:
    result = {"benchmark": "train", "algo": "susacer", **provenance(), "backend": args.backend,
              "num_envs": NUM_ENVS, "host_devices": args.devices, "batch": SAC_BATCH, "evals": args.evals,
              "updates_per_vector_step": 1, "steps": args.steps, "seeds": args.seeds, "ours": "susacer",
              "brax": "sac", "target_ratio": 1.0}
    return result | compare(
        args.envs, args.seeds,
        lambda env_name, seed, report: ours_susacer(env_name, args.backend, args.steps, seed, args.evals, report),
        lambda env_name, seed, report: brax_sac_defaults(env_name, args.backend, args.steps, seed, args.evals,
                                                         report),
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--algo", required=True, choices=ALGOS,
                        help="ppo: against Brax's PPO; sac, sussac: against Brax's SAC, matched; susacer: SusACER "
                             "at its defaults against Brax's SAC at its defaults")
    parser.add_argument("--steps", type=int, default=None, help="default: 3e5 (ppo, susacer), 2e5 (sac, sussac)")
    parser.add_argument("--envs", nargs="+", default=None, help="default: hopper halfcheetah (susacer: hopper)")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--evals", type=int, default=None,
                        help="evaluation intervals (Brax epochs, our chunks); default 4 (ppo), 5 (the others)")
    parser.add_argument("--backend", default="generalized")
    parser.add_argument("--host-devices", type=int, default=1,
                        help="CPU devices of this process, for both sides: ours splits its physics over them "
                             "(envs/sharding.py), Brax's trainers pmap over them")
    parser.add_argument("--frozen", action="store_true",
                        help="ppo only: lr 1e-12, no obs normalisation: both policies stay at their initialisation")
    args = parser.parse_args()
    if args.frozen and args.algo != "ppo":
        parser.error("--frozen is for --algo ppo")
    steps, env_names, evals = DEFAULTS[args.algo]
    args.steps = steps if args.steps is None else args.steps
    args.envs = env_names if args.envs is None else args.envs
    args.evals = evals if args.evals is None else args.evals
    args.devices = use_host_devices(args.host_devices)
    import_brax()
    envs.enable_compilation_cache()
    run = {"ppo": run_ppo, "sac": run_sac, "sussac": run_sac, "susacer": run_susacer}[args.algo]
    print(json.dumps(run(args)))


if __name__ == "__main__":
    main()
