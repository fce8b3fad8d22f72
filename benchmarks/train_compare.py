"""Shared pieces of the end-to-end training benchmarks (bench_train.py, bench_sac.py, bench_ppo.py): one run of our
trainer and one run of Brax's own SAC or PPO trainer, each reporting environment steps/s while learning and the
return it reached, and the per-env summary of several seeds.

Throughput excludes compilation and evaluation: for us the chunks after the first (metrics.csv; for the off-policy
algorithms the first holds the warm-up without updates), for Brax its epochs after the first (its own
``training/sps`` per epoch; the first holds its compilation). Before session 3's last change Brax's figure was
its last epoch alone, which favoured Brax whenever it sped up during a run.
"""

import argparse
import csv
import os
import tempfile
from pathlib import Path

import jax
import numpy as np
from hydra import compose, initialize_config_dir

from envs import sharding
from susacer_jax.train import train

CONFIG_DIR = str(Path(__file__).resolve().parents[1] / "configs")


def ours(overrides: list[str]) -> dict:
    """Train with these config overrides (``logger.progress=false`` added); env steps/s over the chunks after the
    first (which holds the warm-up without updates), compile time and the final evaluation's return."""
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("config", overrides=[*overrides, "logger.progress=false"])
    with tempfile.TemporaryDirectory() as run_dir:
        summary = train(cfg, run_dir, log=lambda *_: None)
        with open(Path(run_dir) / "metrics.csv") as f:
            rows = list(csv.DictReader(f))
        with open(Path(run_dir) / "evaluations.csv") as f:
            curve = [(int(r["step"]), float(r["return_mean"])) for r in csv.DictReader(f)]
    # rows[0] is the end of the first chunk: the rate runs from there to the end. (Before session 6 this started at
    # rows[1], leaving out the first two chunks while Brax's side leaves out one epoch.)
    first, last = rows[0], rows[-1]
    span = float(last["train_s"]) - (float(first["train_s"]) if len(rows) > 1 else 0.0)
    steps = int(last["step"]) - (int(first["step"]) if len(rows) > 1 else 0)
    marks = [(0, 0.0)] + [(int(r["step"]), float(r["train_s"])) for r in rows]
    by_interval = [(s1, (s1 - s0) / (t1 - t0)) for (s0, t0), (s1, t1) in zip(marks, marks[1:], strict=False)]
    return {"env_steps_per_s": steps / span, "compile_s": summary["compile_s"],
            "final_return": summary["final_return"], "curve": curve, "steps_per_s_by_interval": by_interval}


def brax_sac(env_name: str, backend: str, steps: int, **settings) -> dict:
    """Brax's ``agents.sac.train`` on ``brax.envs.get_environment(env_name, backend)`` for ``steps`` environment
    steps; ``settings`` go to ``sac.train`` (episode_length 1000 and one progress report per evaluation added)."""
    from brax.training.agents.sac import train as sac

    return _brax_run(sac.train, env_name, backend, steps, **settings)


def brax_ppo(env_name: str, backend: str, steps: int, **settings) -> dict:
    """Brax's ``agents.ppo.train``, as :func:`brax_sac`."""
    from brax.training.agents.ppo import train as ppo

    return _brax_run(ppo.train, env_name, backend, steps, **settings)


def _brax_run(brax_train, env_name: str, backend: str, steps: int, **settings) -> dict:
    from brax import envs as brax_envs

    if not hasattr(jax, "device_put_replicated"):
        # brax 0.14.2 calls this name, which jax 0.10 removed: the same placement (a leading axis of one copy per
        # device, sharded over the devices), done with device_put.
        def device_put_replicated(x, devices):
            mesh = jax.sharding.Mesh(np.array(devices), ("devices",))
            stacked = jax.tree.map(lambda y: jax.numpy.stack([y] * len(devices)), x)
            return jax.device_put(stacked, jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("devices")))

        jax.device_put_replicated = device_put_replicated
    progress = []
    brax_train(
        environment=brax_envs.get_environment(env_name, backend=backend), num_timesteps=steps,
        episode_length=1000, progress_fn=lambda step, metrics: progress.append((step, metrics)), **settings,
    )
    last = progress[-1][1]
    sps = [float(m["training/sps"]) for _, m in progress if "training/sps" in m]
    # Like ours: the rate over the epochs after the first (which holds Brax's compilation). Every epoch has the
    # same number of steps, so the rate over them is the harmonic mean of their rates.
    later = sps[1:] or sps
    return {"env_steps_per_s": len(later) / sum(1 / rate for rate in later),
            "final_return": float(last["eval/episode_reward"]),
            "curve": [(int(step), float(m["eval/episode_reward"])) for step, m in progress],
            # Brax's first epoch includes its compilation; its later epochs are comparable with our chunks.
            "steps_per_s_by_interval": [(int(step), float(m["training/sps"])) for step, m in progress
                                        if "training/sps" in m]}


def summarize(runs: dict[str, list[dict]]) -> dict:
    """Per side ("ours", "brax": one result per seed): mean env steps/s, final return mean/std, the curves; plus
    the steps/s ratio ours / Brax and the difference of the mean final returns.

    Also the seed-mean steps/s of every evaluation interval and their ratio ours / Brax interval by interval, which
    show how each side's rate moves during a run (Brax's first interval holds its compilation, and its second was
    slow in every session-6 to 8 run, frozen or learning). Session 3's CPU once gave halfcheetah 0.93 s per 32 x 64
    steps with zero actions against 1.20 s with clipped normal ones; on the AVX-512 CPU of sessions 5-8 neither the
    action scale (0 to 3) nor a trained policy (Brax's own, frozen at 3e5 steps) changed the cost of a step."""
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
    row["return_difference"] = row["ours"]["final_return_mean"] - row["brax"]["final_return_mean"]
    return row


def comparison_parser(description: str, default_steps: int) -> argparse.ArgumentParser:
    """The options every ours-vs-Brax benchmark takes: --steps, --envs, --seeds, --backend, --host-devices."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--steps", type=int, default=default_steps)
    parser.add_argument("--envs", nargs="+", default=["hopper", "halfcheetah"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--backend", default="generalized")
    parser.add_argument("--host-devices", type=int, default=1,
                        help="CPU devices of this process, for both sides: ours splits its physics over them "
                             "(envs/sharding.py), Brax's trainers pmap over them")
    return parser


def use_host_devices(count: int) -> int:
    """Give this process ``count`` CPU devices (before JAX starts) and return how many it has."""
    if count < 1:
        raise SystemExit(f"error: --host-devices={count} must be an integer >= 1")
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {sharding.HOST_DEVICE_FLAG}={count}"
    if len(jax.devices()) != count:
        raise RuntimeError(f"--host-devices={count}, but JAX started with {len(jax.devices())} devices")
    return count


def compare(env_names: list[str], seeds: list[int], run_ours, run_brax) -> dict:
    """Per env, every seed on both sides (``run_ours(env_name, seed)`` / ``run_brax(env_name, seed)``), then
    :func:`summarize`: {env_name: row}, each row with the order the sides ran in per seed ("first").

    The side that runs first alternates from seed to seed (ours first for the 1st, 3rd, ... seed). Until session 7
    ours always ran first; on this shared machine the rate of a run depends on when it runs, so a fixed order can
    favour one side. Session 7, PPO hopper, seed 0, one CPU: ours / Brax 0.92 with ours first, 0.965 with Brax first.
    """
    runners = {"ours": run_ours, "brax": run_brax}
    result = {}
    for env_name in env_names:
        runs = {"ours": [], "brax": []}
        first = []
        for index, seed in enumerate(seeds):
            order = ("ours", "brax") if index % 2 == 0 else ("brax", "ours")
            for side in order:
                runs[side].append(runners[side](env_name, seed))
            first.append(order[0])
        result[env_name] = summarize(runs) | {"first": first}
    return result
