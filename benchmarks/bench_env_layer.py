"""Our Brax environment layer (envs/brax_env.py, each reset mode) against Brax's own training wrapper, in one run.

Per layer: 64 envs, ``--steps`` vector steps of clipped standard-normal actions as one jitted ``lax.scan``, best of
4 timed repeats after a warm-up, interleaved so that all layers see the same machine. Layers: ours with reset mode
``pool`` (the default), ``cond`` and ``where``; ``brax.envs.training.wrap`` (EpisodeWrapper + VmapWrapper +
AutoResetWrapper, as Brax's PPO/SAC trainers use it); and the bare vmapped Brax step with no episode handling at all
(a bound, not a usable env). Figures: env steps/s of each, and ours / Brax per reset mode. Prints one JSON line.

    python benchmarks/bench_env_layer.py [--env hopper] [--backend generalized] [--steps 64]
"""

import argparse
import json
import time

import jax
import jax.numpy as jnp

import envs
from envs import brax_env

NUM_ENVS, REPEATS = 64, 4


def rollout(step, action_size: int, steps: int):
    """A jitted scan of ``steps`` vector steps of clipped standard-normal actions: (state, key) -> state.

    step(state, action [NUM_ENVS, action_size]) -> state, for whichever layer is timed.
    """

    def run(state, key):
        def body(carry, _):
            state, key = carry
            key, action_key = jax.random.split(key)
            action = jnp.clip(jax.random.normal(action_key, (NUM_ENVS, action_size)), -1, 1)
            return (step(state, action), key), None

        return jax.lax.scan(body, (state, key), None, length=steps)[0][0]

    return jax.jit(run)


def our_layer(name: str, backend: str, mode: str, steps: int):
    env = brax_env.make_vec_env(name, backend, NUM_ENVS, 1000, reset_mode=mode)
    step = lambda state, action: env.step(state, action)[0]
    return rollout(step, env.action_size, steps), jax.jit(env.reset)(jax.random.PRNGKey(1))


def bare_step(name: str, backend: str, steps: int):
    env = brax_env.make_vec_env(name, backend, NUM_ENVS, 1000)
    return rollout(env.raw_step, env.action_size, steps), jax.jit(env.reset)(jax.random.PRNGKey(1)).physics


def brax_layer(name: str, backend: str, steps: int):
    from brax import envs as brax_envs

    env = brax_envs.training.wrap(brax_envs.get_environment(name, backend=backend), episode_length=1000)
    keys = jax.random.split(jax.random.PRNGKey(0), NUM_ENVS)
    return rollout(env.step, env.action_size, steps), jax.jit(env.reset)(keys)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="hopper")
    parser.add_argument("--backend", default="generalized")
    parser.add_argument("--steps", type=int, default=64)
    args = parser.parse_args()
    envs.enable_compilation_cache()
    layers = {f"ours_{mode}": our_layer(args.env, args.backend, mode, args.steps) for mode in brax_env.RESET_MODES}
    layers["brax_training_wrap"] = brax_layer(args.env, args.backend, args.steps)
    layers["bare_step_no_reset"] = bare_step(args.env, args.backend, args.steps)
    states = {k: jax.block_until_ready(run(state, jax.random.PRNGKey(2))) for k, (run, state) in layers.items()}
    best = dict.fromkeys(layers, float("inf"))
    for repeat in range(REPEATS):
        for k, (run, _) in layers.items():
            start = time.perf_counter()
            states[k] = jax.block_until_ready(run(states[k], jax.random.PRNGKey(3 + repeat)))
            best[k] = min(best[k], time.perf_counter() - start)
    rates = {k: NUM_ENVS * args.steps / seconds for k, seconds in best.items()}
    brax_rate = rates["brax_training_wrap"]
    result = {"benchmark": "env_layer", "env": args.env, "backend": args.backend, "num_envs": NUM_ENVS,
              "steps": args.steps, "env_steps_per_s": rates,
              **{f"{mode}_vs_brax": rates[f"ours_{mode}"] / brax_rate for mode in brax_env.RESET_MODES}}
    print(json.dumps(result))


if __name__ == "__main__":
    main()
