"""Env steps/s of the host backend (envs/host_env.py) against Gymnasium's own vector envs, random actions.

    python benchmarks/bench_host_env.py [--env-id HopperBulletEnv-v0] [--num-envs 1 8] [--steps 1000]
                                        [--repeats 3] [--workers 0 1+host 8]

Prints ONE JSON line on stdout (progress goes to stderr). For each num_envs, steps/s = num_envs * steps / seconds
(best and median over --repeats timed runs, after one warm-up run; for the scan, its first, compiling call) of:
  gym_sync        gymnasium.vector.SyncVectorEnv (all envs in this process), stepped in a Python loop
  gym_async       gymnasium.vector.AsyncVectorEnv (one process per env, shared memory), Python loop (num_envs > 1)
  host_raw_<w>    our host env with worker layout w, `raw_step` in a Python loop: the simulators plus our pipes,
                  no JAX
  host_scan_<w>   our `VecEnv.step` inside one jitted `lax.scan` of --steps steps (one io_callback per step):
                  what the training loop pays; the gap to host_raw_<w> is the callback overhead
Worker layouts w: "k" = k worker processes ("0": every env in this process), "k+host" = k workers plus a share
stepped in this process meanwhile. The default layout (`host_env.default_workers`) always runs; for
num_envs > 1, --workers adds others. All Gymnasium vector envs use AutoresetMode.SAME_STEP, as ours does.
Build times (worker start-up included) are reported under "build_s". The load average is recorded, since other
jobs may share the cores.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

import jax
import numpy as np

from envs import host_env


def log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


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


def bench_gym(env_id: str, num_envs: int, steps: int, repeats: int, mode: str) -> dict:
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


def bench_host(env_id: str, num_envs: int, steps: int, repeats: int, layout: tuple[int, bool]) -> tuple[dict, dict]:
    t0 = time.perf_counter()
    venv = host_env.make_gym_vec_env(env_id, num_envs, num_workers=layout[0], share_with_host=layout[1])
    host = host_env.host_env_of(venv)
    build_s = time.perf_counter() - t0
    try:
        # (1) raw_step in a Python loop: host work only.
        physics, _ = host.host_reset(np.uint32(0))
        actions = np.random.default_rng(0).uniform(-1, 1, (steps, num_envs, venv.action_size)).astype(np.float32)
        box = [physics]

        def run_raw() -> None:
            for action in actions:
                box[0] = venv.raw_step(box[0], action)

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env-id", default="HopperBulletEnv-v0")
    parser.add_argument("--num-envs", type=int, nargs="+", default=[1, 8])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--workers", nargs="*", default=["0", "2", "1+host", "8"], help="worker layouts for num_envs > 1"
    )
    args = parser.parse_args()

    # PyBullet's C code prints "argv[0]=" on stdout for every env it builds: send fd 1 to stderr, so that the
    # JSON line is all that stdout gets.
    json_out = os.fdopen(os.dup(1), "w")
    sys.stdout.flush()
    os.dup2(2, 1)

    results: dict = {}
    for num_envs in args.num_envs:
        row: dict = {}
        for mode in ("sync", "async") if num_envs > 1 else ("sync",):
            log(f"gym_{mode} num_envs={num_envs}")
            row[f"gym_{mode}"] = bench_gym(args.env_id, num_envs, args.steps, args.repeats, mode)
        layouts = [host_env.default_workers(num_envs)]
        if num_envs > 1:
            layouts += [parse_layout(w) for w in args.workers]
        for layout in dict.fromkeys(layouts):
            name = layout_name(*layout)
            log(f"host num_envs={num_envs} workers={name}")
            row[f"host_raw_{name}"], row[f"host_scan_{name}"] = bench_host(
                args.env_id, num_envs, args.steps, args.repeats, layout
            )
        results[str(num_envs)] = row

    print(
        json.dumps(
            {
                "benchmark": "host_env",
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
        ),
        file=json_out,
        flush=True,
    )


if __name__ == "__main__":
    main()
