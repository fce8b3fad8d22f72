"""Environment steps/s of SusACER's collect step against the raw vmapped Brax ``env.step`` in the same scan.

collect = actor forward + Gaussian draw + sustain decision (vmapped) + env step with auto-reset + replay add, with
no learning; raw = the Brax step alone (no auto-reset, no bookkeeping) on the same env, backend and num_envs.
Both run as ``lax.scan`` over ``--steps`` vector steps inside one jit. Prints one JSON line.

A Brax step's cost depends on the state it steps (contacts), so the raw step replays the very actions the collect
step executed (recorded in a first collect pass, clipped to [-1, 1] as the env does), from the same start: both sides
simulate the same kind of motion. The raw step with zero actions, the measure of earlier sessions, is reported
beside it, and so is our env layer's ``env.step`` (auto-reset included) on the same actions: the raw step never
resets, so its fallen bodies keep touching the floor, and only the env layer steps the same states as collect.
The machine is shared and noisy, so the timed calls alternate between the sides, ``--rounds`` times, and each
side's best is kept.

    python benchmarks/bench_rollout.py [--env hopper] [--backend generalized] [--num-envs 64] [--steps 200]
"""

import argparse
import json
from collections.abc import Callable

import jax
import jax.numpy as jnp
from measure import cpu_description, interleaved_seconds, stopwatch

import envs
from susacer_jax.algos.acer import AcerConfig, make_acer, make_hyper


def best_times(functions: dict[str, tuple[Callable, object]], rounds: int) -> dict[str, float]:
    """Best wall time (s) of each ``fn(arg)``, the calls alternating between the functions ``rounds`` times."""
    for fn, arg in functions.values():
        jax.block_until_ready(fn(arg))  # compile and warm up

    timers = {
        name: stopwatch(lambda fn=fn, arg=arg: jax.block_until_ready(fn(arg))) for name, (fn, arg) in functions.items()
    }
    return {name: min(seconds) for name, seconds in interleaved_seconds(timers, rounds).items()}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="hopper")
    parser.add_argument("--backend", default="generalized")
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--rounds", type=int, default=10)
    args = parser.parse_args()
    envs.enable_compilation_cache()
    env = envs.make(args.env, args.backend, args.num_envs)
    agent = make_acer(env, AcerConfig(capacity_per_env=10_000))
    hyper = make_hyper(e0=4.0, te=3e4, actor_lr=3e-5, critic_lr=1e-4, b=3.0, sigma0=0.4, gamma=0.99, bound_penalty=0.1)
    state = jax.jit(agent.init)(jax.random.PRNGKey(0), hyper)

    def collect_scan(state):
        def body(s, _):
            s = agent.collect_step(s)[0]
            return s, jnp.clip(s.sustain.previous_action, env.action_low, env.action_high)

        return jax.lax.scan(body, state, None, length=args.steps)

    collect = jax.jit(lambda s: collect_scan(s)[0])
    executed = jax.jit(collect_scan)(state)[1]  # [steps, num_envs, action_size]
    zero_action = jnp.zeros((env.num_envs, env.action_size))

    @jax.jit
    def raw(physics):
        return jax.lax.scan(lambda p, action: (env.raw_step(p, action), None), physics, executed)[0]

    @jax.jit
    def raw_zero(physics):
        return jax.lax.scan(lambda p, _: (env.raw_step(p, zero_action), None), physics, None, length=args.steps)[0]

    @jax.jit
    def env_layer(env_state):
        return jax.lax.scan(lambda s, action: (env.step(s, action)[0], None), env_state, executed)[0]

    physics = state.env_state.physics
    sides = {
        "raw": (raw, physics),
        "raw_zero": (raw_zero, physics),
        "env_layer": (env_layer, state.env_state),
        "collect": (collect, state),
    }
    best = best_times(sides, args.rounds)
    env_steps = args.steps * env.num_envs
    print(json.dumps({
        "benchmark": "rollout", "cpu": cpu_description(),
        "env": env.name, "backend": env.backend, "num_envs": env.num_envs,
        "raw_env_steps_per_s": env_steps / best["raw"], "collect_env_steps_per_s": env_steps / best["collect"],
        "ratio": best["raw"] / best["collect"],
        "raw_zero_action_env_steps_per_s": env_steps / best["raw_zero"],
        "ratio_to_zero_action_raw": best["raw_zero"] / best["collect"],
        "env_layer_env_steps_per_s": env_steps / best["env_layer"],
        "ratio_to_env_layer": best["env_layer"] / best["collect"],
        "target_ratio": 0.85,
    }))


if __name__ == "__main__":
    main()
