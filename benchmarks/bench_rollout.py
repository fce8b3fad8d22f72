"""Environment steps/s of SusACER's collect step against the raw vmapped Brax ``env.step`` in the same scan.

collect = actor forward + Gaussian draw + sustain decision (vmapped) + env step with auto-reset + replay add, with
no learning; raw = the Brax step alone (no auto-reset, no bookkeeping) on the same env, backend and num_envs.
Both run as ``lax.scan`` over ``--steps`` vector steps inside one jit. Prints one JSON line.

    python benchmarks/bench_rollout.py [--env hopper] [--backend generalized] [--num-envs 64] [--steps 200]
"""

import argparse
import json
import time

import jax
import jax.numpy as jnp

import envs
from susacer_jax.algos.acer import AcerConfig, make_acer, make_hyper


def best_time(fn, state, repeats: int = 5) -> float:
    state = jax.block_until_ready(fn(state))
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        state = jax.block_until_ready(fn(state))
        best = min(best, time.perf_counter() - start)
    return best


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="hopper")
    parser.add_argument("--backend", default="generalized")
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--steps", type=int, default=200)
    args = parser.parse_args()
    envs.enable_compilation_cache()
    env = envs.make(args.env, args.backend, args.num_envs)
    agent = make_acer(env, AcerConfig(capacity_per_env=10_000))
    hyper = make_hyper(e0=4.0, te=3e4, actor_lr=3e-5, critic_lr=1e-4, b=3.0, sigma0=0.4, gamma=0.99, bound_penalty=0.1)
    state = jax.jit(agent.init)(jax.random.PRNGKey(0), hyper)
    zero_action = jnp.zeros((env.num_envs, env.action_size))

    @jax.jit
    def raw(physics):
        return jax.lax.scan(lambda p, _: (env.raw_step(p, zero_action), None), physics, None, length=args.steps)[0]

    @jax.jit
    def collect(state):
        return jax.lax.scan(lambda s, _: (agent.collect_step(s)[0], None), state, None, length=args.steps)[0]

    env_steps = args.steps * env.num_envs
    raw_s = best_time(raw, state.env_state.physics)
    collect_s = best_time(collect, state)
    print(json.dumps({
        "benchmark": "rollout", "env": env.name, "backend": env.backend, "num_envs": env.num_envs,
        "raw_env_steps_per_s": env_steps / raw_s, "collect_env_steps_per_s": env_steps / collect_s,
        "ratio": raw_s / collect_s, "target_ratio": 0.85,
    }))


if __name__ == "__main__":
    main()
