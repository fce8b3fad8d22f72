"""The host simulators (PyBullet, MuJoCo: envs/host_env.py, envs/host_vec_env.py): our host backend against
Gymnasium's vector envs, and the training loop on it against its parts.

Two measurements, each printing one JSON line on stdout (progress, and what PyBullet's C code prints, go to
stderr):

``env``: env steps/s on random actions. For each num_envs, steps/s = num_envs * steps / seconds (best and median
over ``--repeats`` timed runs, after one warm-up run; for the scan, its first, compiling call) of:
  gym_sync        gymnasium.vector.SyncVectorEnv (all envs in this process), stepped in a Python loop
  gym_async       gymnasium.vector.AsyncVectorEnv (one process per env, shared memory), Python loop (num_envs > 1)
  host_raw_<w>    our host env with worker layout w, `raw_step` in a Python loop: the simulators plus our pipes,
                  no JAX
  host_scan_<w>   our `VecEnv.step` inside one jitted `lax.scan` of --steps steps (one io_callback per step):
                  what the training loop pays; the gap to host_raw_<w> is the callback overhead
Worker layouts w: "k" = k worker processes ("0": every env in this process), "k+host" = k workers plus a share
stepped in this process meanwhile. The default layout (`host_env.default_workers`) always runs; for num_envs > 1,
--workers adds others. All Gymnasium vector envs use AutoresetMode.SAME_STEP, as ours does. Build times (worker
start-up included) are reported under "build_s". The load average is recorded, since other jobs may share the
cores.

``loop``: HopperBulletEnv-v0 with 1 and with 8 environments at the paper's replay ratio (one update of batch 256,
n 4, per environment step):
- raw: the host vector env stepping random actions in a plain Python loop (``HostVecEnv.raw_step``);
- update: one SusACER update at Hopper's shapes (``update.time_update``);
- train: the real trainer (``experiment=paper_hopper``) in env steps/s over the chunks after learning started.
overhead = train time per env step / (raw time per env step + update time) - 1 (target <= 0.2). With 1 env the
trainer's rate is also set against the authors' released code and sbx's SAC, at the rates docs/benchmarks.md
gives for a machine like the one these benchmarks first ran on, and turned into hours for a 3e6-step paper run.

    PYTHONPATH=. python benchmarks/host_loop.py env [--env-id HopperBulletEnv-v0] [--num-envs 1 8] [--steps 1000]
                                                    [--repeats 3] [--workers 0 1+host 8]
    PYTHONPATH=. python benchmarks/host_loop.py loop [--steps 6000] [--learning-starts 1000]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np
from hydra import compose, initialize_config_dir
from measure import log, provenance

import envs
from envs import host_env, host_vec_env
from susacer_jax.paths import config_dir
from susacer_jax.run.loop import train

CONFIG_DIR = str(config_dir())
# env steps/s of the authors' released code and of sbx's SAC on PyBullet hopper (docs/benchmarks.md, host loop)
RELEASED_CODE_STEPS_PER_S, SBX_SAC_STEPS_PER_S, PAPER_STEPS = 42.0, 287.0, 3_000_000


# --- env ----------------------------------------------------------------------------------------------------------


def rate(num_envs: int, steps: int, seconds: list[float]) -> dict:
    return {
        "steps_per_s_best": round(num_envs * steps / min(seconds), 1),
        "steps_per_s_median": round(num_envs * steps / statistics.median(seconds), 1),
        "us_per_vector_step_median": round(1e6 * statistics.median(seconds) / steps, 1),
    }


def timed(run, repeats: int, warm_up: bool = True) -> list[float]:
    if warm_up:
        run()
    seconds = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        seconds.append(time.perf_counter() - t0)
    return seconds


def gym_rates(env_id: str, num_envs: int, steps: int, repeats: int, mode: str) -> dict:
    import gymnasium as gym
    import pybullet_envs_gymnasium  # noqa: F401  (registers the Bullet ids)

    t0 = time.perf_counter()
    kwargs = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}
    if mode == "async":
        # Plain fork is unsafe once JAX has started its threads; forkserver also spares each env a re-import.
        kwargs.update(shared_memory=True, context="forkserver")
    vec = gym.make_vec(env_id, num_envs, vectorization_mode=mode, vector_kwargs=kwargs)
    vec.reset(seed=0)
    build_s = time.perf_counter() - t0
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, *vec.action_space.shape)).astype(np.float32)

    def run() -> None:
        for action in actions:
            vec.step(action)

    try:
        return {**rate(num_envs, steps, timed(run, repeats)), "build_s": round(build_s, 2)}
    finally:
        vec.close()


def parse_layout(layout: str) -> tuple[int, bool]:
    workers, _, host = layout.partition("+")
    return int(workers), host == "host"


def layout_name(num_workers: int, share_with_host: bool) -> str:
    return f"{num_workers}+host" if share_with_host and num_workers else str(num_workers)


def host_rates(env_id: str, num_envs: int, steps: int, repeats: int, layout: tuple[int, bool]) -> tuple[dict, dict]:
    t0 = time.perf_counter()
    venv = host_vec_env.make_gym_vec_env(env_id, num_envs, num_workers=layout[0], share_with_host=layout[1])
    host = host_vec_env.host_env_of(venv)
    build_s = time.perf_counter() - t0
    try:
        # (1) raw_step in a Python loop: host work only.
        physics, _ = host.host_reset(np.uint32(0))
        actions = np.random.default_rng(0).uniform(-1, 1, (steps, num_envs, venv.action_size)).astype(np.float32)
        box = [physics]

        def run_raw() -> None:
            for action in actions:
                box[0] = venv.host.raw_step(box[0], action)

        raw = {**rate(num_envs, steps, timed(run_raw, repeats)), "build_s": round(build_s, 2)}

        # (2) VecEnv.step in one jitted lax.scan, random actions drawn inside the scan.
        def rollout(state, key):
            def body(state, key):
                action = jax.random.uniform(key, (num_envs, venv.action_size), minval=-1.0, maxval=1.0)
                state, result = venv.step(state, action)
                return state, result.reward

            return jax.lax.scan(body, state, jax.random.split(key, steps))

        rollout = jax.jit(rollout)
        state_box = [jax.jit(venv.reset)(jax.random.PRNGKey(0))]
        keys = iter(jax.random.split(jax.random.PRNGKey(1), repeats + 2))

        def run_scan() -> None:
            state, rewards = rollout(state_box[0], next(keys))
            rewards.block_until_ready()
            state_box[0] = state

        t0 = time.perf_counter()
        run_scan()  # compiles
        first_call_s = time.perf_counter() - t0
        scan = {
            **rate(num_envs, steps, timed(run_scan, repeats, warm_up=False)),
            "first_call_s": round(first_call_s, 2),
        }
        return raw, scan
    finally:
        host.close()


def host_env_rates(args) -> dict:
    results: dict = {}
    for num_envs in args.num_envs:
        row: dict = {}
        for mode in ("sync", "async") if num_envs > 1 else ("sync",):
            log(f"gym_{mode} num_envs={num_envs}")
            row[f"gym_{mode}"] = gym_rates(args.env_id, num_envs, args.steps, args.repeats, mode)
        layouts = [host_env.default_workers(num_envs)]
        if num_envs > 1:
            layouts += [parse_layout(w) for w in args.workers]
        for layout in dict.fromkeys(layouts):
            name = layout_name(*layout)
            log(f"host num_envs={num_envs} workers={name}")
            row[f"host_raw_{name}"], row[f"host_scan_{name}"] = host_rates(
                args.env_id, num_envs, args.steps, args.repeats, layout
            )
        results[str(num_envs)] = row
    return {
        "benchmark": "host_env",
        **provenance(),
        "env_id": args.env_id,
        "steps": args.steps,
        "repeats": args.repeats,
        "results": results,
        "default_workers": {str(n): layout_name(*host_env.default_workers(n)) for n in args.num_envs},
        "cores": len(os.sched_getaffinity(0)),
        "load_avg_1m_end": round(os.getloadavg()[0], 2),
        "jax": jax.__version__,
        "jax_backend": jax.default_backend(),
        "python": platform.python_version(),
    }


# --- loop ---------------------------------------------------------------------------------------------------------


def raw_rate(num_envs: int, steps: int = 2000) -> float:
    venv = envs.make("hopper", "pybullet", num_envs)
    physics = venv.reset(jax.random.PRNGKey(0)).physics
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, num_envs, venv.action_size)).astype(np.float32)
    start = time.perf_counter()
    for t in range(steps):
        physics = venv.host.raw_step(physics, actions[t])
    steps_per_s = steps * num_envs / (time.perf_counter() - start)
    host_env.close_all()
    return steps_per_s


def train_rate(num_envs: int, steps: int, learning_starts: int) -> float:
    overrides = ["experiment=paper_hopper", f"num_envs={num_envs}", f"total_timesteps={steps}",
                 f"eval.interval={(steps - learning_starts) // 2}", f"algo.learning_starts={learning_starts}",
                 "eval.episodes=1", "env.episode_length=200", "logger.progress=false"]
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("config", overrides=overrides)
    with tempfile.TemporaryDirectory() as run_dir:
        train(cfg, run_dir, log=lambda *_: None)
        with open(Path(run_dir) / "metrics.csv") as f:
            rows = list(csv.DictReader(f))
    host_env.close_all()
    first, last = rows[0], rows[-1]  # rows[0] holds the warm-up; the later chunks learn at every step
    return (int(last["step"]) - int(first["step"])) / (float(last["train_s"]) - float(first["train_s"]))


def loop(args) -> dict:
    from update import time_update

    update_ms = time_update(4, 100, obs_dim=15, action_dim=3)["update_ms"]
    result = {"benchmark": "host_loop", **provenance(), "env": "HopperBulletEnv-v0", "n": 4, "batch": 256,
              "update_ms": update_ms}
    for num_envs in (1, 8):
        raw = raw_rate(num_envs)
        trained = train_rate(num_envs, args.steps, args.learning_starts)
        expected_s_per_step = 1 / raw + update_ms / 1e3  # one update per environment step
        result[f"envs{num_envs}"] = {"raw_env_steps_per_s": raw, "train_env_steps_per_s": trained,
                                     "overhead": (1 / trained) / expected_s_per_step - 1}
    paper_rate = result["envs1"]["train_env_steps_per_s"]
    result.update({
        "target_overhead": 0.2,
        "vs_released_code": paper_rate / RELEASED_CODE_STEPS_PER_S, "target_vs_released_code": 10.0,
        "vs_sbx_sac": paper_rate / SBX_SAC_STEPS_PER_S, "target_vs_sbx_sac": 1.5,
        "paper_run_hours": PAPER_STEPS / paper_rate / 3600, "target_paper_run_hours": 2.0,
    })
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    measurements = parser.add_subparsers(dest="part", required=True)
    p = measurements.add_parser("env", help="our host backend against Gymnasium's vector envs")
    p.add_argument("--env-id", default="HopperBulletEnv-v0")
    p.add_argument("--num-envs", type=int, nargs="+", default=[1, 8])
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--workers", nargs="*", default=["0", "2", "1+host", "8"], help="worker layouts for num_envs > 1")
    p = measurements.add_parser("loop", help="the trainer on PyBullet hopper against its parts")
    p.add_argument("--steps", type=int, default=6000)
    p.add_argument("--learning-starts", type=int, default=1000)
    args = parser.parse_args()

    # PyBullet's C code prints "argv[0]=" on stdout for every env it builds: send fd 1 to stderr, so that the
    # JSON line is all that stdout gets.
    json_out = os.fdopen(os.dup(1), "w")
    sys.stdout.flush()
    os.dup2(2, 1)
    result = {"env": host_env_rates, "loop": loop}[args.part](args)
    print(json.dumps(result), file=json_out, flush=True)


if __name__ == "__main__":
    main()
