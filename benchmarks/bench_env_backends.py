"""Env steps/s of every Brax backend for each env: `jax.lax.scan` over `VecEnv.step` with zero actions.

    python benchmarks/bench_env_backends.py [--envs ant hopper] [--backends mjx generalized]
                                            [--num-envs 64] [--steps 100]

Prints one JSON line on stdout (progress goes to stderr). Per (env, backend): construction time
(`envs.make`), compile time of the jitted reset and of the scanned rollout (first call, compile included),
and steps/s = num_envs * steps / seconds per rollout (best and median over --repeats calls). A backend
that fails gets {"error": "..."} instead. The persistent compilation cache is left off so compile times
are cold.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import statistics
import sys
import time

import jax
import jax.numpy as jnp

import envs
from envs import brax_env

with contextlib.redirect_stdout(sys.stderr):  # mujoco prints "Failed to import warp" on import
    import brax.envs  # noqa: F401

BENCH_ENVS = ("ant", "halfcheetah", "hopper", "walker2d")


def log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def bench_one(
    name: str, backend: str, num_envs: int, steps: int, repeats: int, episode_length: int, reset_mode: str
) -> dict:
    t0 = time.perf_counter()
    venv = brax_env.make_vec_env(name, backend, num_envs, episode_length, reset_mode=reset_mode)
    construct_s = time.perf_counter() - t0

    zero_action = jnp.zeros((num_envs, venv.action_size), jnp.float32)

    def rollout(state: envs.EnvState) -> tuple[envs.EnvState, jax.Array]:
        def body(state, _):
            state, result = venv.step(state, zero_action)
            return state, result.reward

        state, rewards = jax.lax.scan(body, state, length=steps)  # rewards: [steps, num_envs]
        return state, rewards.sum()

    reset = jax.jit(venv.reset)
    t0 = time.perf_counter()
    state = jax.block_until_ready(reset(jax.random.PRNGKey(0)))
    reset_compile_s = time.perf_counter() - t0

    rollout = jax.jit(rollout)
    t0 = time.perf_counter()
    state, _ = jax.block_until_ready(rollout(state))
    compile_s = time.perf_counter() - t0

    run_s = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        state, _ = jax.block_until_ready(rollout(state))
        run_s.append(time.perf_counter() - t0)
    env_steps = num_envs * steps
    return {
        "steps_per_s": round(env_steps / min(run_s)),
        "steps_per_s_median": round(env_steps / statistics.median(run_s)),
        "construct_s": round(construct_s, 2),
        "reset_compile_s": round(reset_compile_s, 2),
        "compile_s": round(compile_s, 2),
        "obs_size": venv.obs_size,
        "action_size": venv.action_size,
        "dt": venv.dt,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=list(BENCH_ENVS), choices=envs.ENV_NAMES)
    parser.add_argument("--backends", nargs="+", default=list(envs.BACKENDS), choices=envs.BACKENDS)
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--steps", type=int, default=100, help="env steps per scanned rollout")
    parser.add_argument("--repeats", type=int, default=5, help="timed rollouts after the compiling one")
    parser.add_argument(
        "--episode-length", type=int, default=1000, help="1 makes every step reset every env (worst case)"
    )
    parser.add_argument("--reset-mode", default="cond", choices=brax_env.RESET_MODES)
    args = parser.parse_args(argv)

    results: dict[str, dict[str, dict]] = {}
    fastest: dict[str, str] = {}
    for name in args.envs:
        results[name] = {}
        for backend in args.backends:
            log(f"{name}/{backend} ...")
            try:
                results[name][backend] = bench_one(
                    name, backend, args.num_envs, args.steps, args.repeats, args.episode_length, args.reset_mode
                )
            except Exception as error:  # a failing backend is a result, not a crash
                results[name][backend] = {"error": f"{type(error).__name__}: {error}".splitlines()[0][:500]}
            log(f"{name}/{backend}: {results[name][backend]}")
        ok = {b: r["steps_per_s"] for b, r in results[name].items() if "steps_per_s" in r}
        if ok:
            fastest[name] = max(ok, key=ok.get)

    report = {
        "bench": "env_backends",
        "device": f"{jax.devices()[0].platform}:{jax.devices()[0].device_kind}",
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "num_envs": args.num_envs,
        "steps": args.steps,
        "repeats": args.repeats,
        "episode_length": args.episode_length,
        "reset_mode": args.reset_mode,
        "fastest": fastest,
        "results": results,
    }
    print(json.dumps(report), flush=True)


if __name__ == "__main__":
    main()
