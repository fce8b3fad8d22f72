"""Our Brax environment layer (envs/brax_env.py, each reset mode) against Brax's own training wrapper, in one run.

Per layer: 64 envs, ``--steps`` vector steps of clipped standard-normal actions as one jitted ``lax.scan``, timed in
alternating rounds (the order rotating) after a warm-up, so that all layers see the same stretch of the machine.
Layers: ours with reset mode ``pool`` (the default), ``cond`` and ``where``; ours (``pool``) with each device
stepping its own environments for the whole scan (``ours_pool_per_device``: ``sharding.per_device``, as PPO's rollout
runs since session 15); ``brax.envs.training.wrap``
(EpisodeWrapper + VmapWrapper + AutoResetWrapper, as Brax's PPO/SAC trainers use it); and our bare vmapped Brax step
with no episode handling at all (a bound, not a usable env). Figures: env steps/s of each (best and median over the
rounds), and ours / Brax per reset mode (best against best, and the median of each round's ratio). Prints one JSON
line.

With several CPU devices (``--host-devices``, default one per core, as ``train.py`` runs), each layer runs as its
trainer runs it: ours split over the devices (``spread``: the physics split, what an agent reads gathered whole
every step), the bare step on the split physics with nothing gathered, and Brax's wrapper under ``jax.pmap`` with
64 / devices envs per device (as Brax's trainers pmap it; nothing moves between devices until the scan ends).

    PYTHONPATH=. python benchmarks/bench_env_layer.py [--env hopper] [--backend generalized] [--steps 64]
                                                      [--rounds 8] [--host-devices N]

Session 13, halfcheetah, 2 devices, 16 rounds of 32 steps (a first version of this script): ours (pool) 1426,
the bare step 1464, Brax pmapped 1473 env steps/s (medians); ours / Brax 0.965 (median of the rounds' ratios).
"""

import argparse
import json

import jax
import jax.numpy as jnp
import numpy as np
from measure import interleaved_seconds, stopwatch
from train_compare import use_host_devices

import envs
from envs import brax_env, sharding

NUM_ENVS = 64


def rollout(step, num_envs: int, action_size: int, steps: int, rows=lambda action: action):
    """A scan of ``steps`` vector steps of clipped standard-normal actions: (state, key) -> state (not jitted).

    step(state, action [num_envs, action_size]) -> state, for whichever layer is timed.
    """

    def run(state, key):
        def body(carry, _):
            state, key = carry
            key, action_key = jax.random.split(key)
            action = jnp.clip(jax.random.normal(action_key, (num_envs, action_size)), -1, 1)
            return (step(state, rows(action)), key), None

        return jax.lax.scan(body, (state, key), None, length=steps)[0][0]

    return run


def our_layer(name: str, backend: str, mode: str, steps: int, bare: bool = False):
    """(run(state, round) -> state, initial state) of our env with reset ``mode``, split over the devices; with
    ``bare``, its raw vmapped physics step instead (no episode handling, nothing gathered)."""
    env = brax_env.make_vec_env(name, backend, NUM_ENVS, 1000, reset_mode=mode, spread=True)
    step = env.raw_step if bare else (lambda state, action: env.step(state, action)[0])
    run = jax.jit(rollout(step, NUM_ENVS, env.action_size, steps), donate_argnums=0)
    state = jax.jit(env.reset)(jax.random.PRNGKey(1))
    return (lambda state, r: run(state, jax.random.PRNGKey(r))), state.physics if bare else state


def our_layer_per_device(name: str, backend: str, steps: int):
    """As :func:`our_layer` with reset ``pool``, but each device steps its own environments for the whole scan
    (``sharding.per_device`` with ``env.share``, as PPO's rollout runs): the actions of all environments are drawn
    on every device, which takes its own rows, and nothing moves between the devices until the scan ends."""
    env = brax_env.make_vec_env(name, backend, NUM_ENVS, 1000, spread=True)

    def on_device(share, state, key, device):
        def rows(action):
            return sharding.device_rows(action, device, share.num_envs)

        step = rollout(lambda s, action: share.step(s, action)[0], NUM_ENVS, share.action_size, steps, rows)
        return step(state, key), (), ()  # no per-step outputs, no totals

    run = jax.jit(lambda state, key: sharding.per_device(on_device, env, state, key)[0], donate_argnums=0)
    return (lambda state, r: run(state, jax.random.PRNGKey(r))), jax.jit(env.reset)(jax.random.PRNGKey(1))


def brax_layer(name: str, backend: str, steps: int):
    """Brax's training wrapper, pmapped over the devices with NUM_ENVS / devices envs each (vmapped on one)."""
    from brax import envs as brax_envs

    env = brax_envs.training.wrap(brax_envs.get_environment(name, backend=backend), episode_length=1000)
    devices = jax.device_count()
    keys = jax.random.split(jax.random.PRNGKey(0), NUM_ENVS).reshape(devices, NUM_ENVS // devices, -1)
    run = jax.pmap(rollout(env.step, NUM_ENVS // devices, env.action_size, steps), donate_argnums=0)
    return (lambda state, r: run(state, jax.random.split(jax.random.PRNGKey(r), devices))), jax.pmap(env.reset)(keys)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="hopper")
    parser.add_argument("--backend", default="generalized")
    parser.add_argument("--steps", type=int, default=64)
    parser.add_argument("--rounds", type=int, default=8)
    parser.add_argument("--host-devices", type=int, default=sharding.core_count(),
                        help="CPU devices of this process (default: one per core, as the trainer runs)")
    args = parser.parse_args()
    devices = use_host_devices(args.host_devices)
    if NUM_ENVS % devices:
        raise SystemExit(f"error: --host-devices={devices} must divide the {NUM_ENVS} environments")
    envs.enable_compilation_cache()
    layers = {f"ours_{mode}": our_layer(args.env, args.backend, mode, args.steps) for mode in brax_env.RESET_MODES}
    layers["ours_pool_per_device"] = our_layer_per_device(args.env, args.backend, args.steps)
    layers["brax_training_wrap"] = brax_layer(args.env, args.backend, args.steps)
    layers["bare_step_no_reset"] = our_layer(args.env, args.backend, "pool", args.steps, bare=True)
    # Two warm-up calls: the first compiles for the initial state's layout, the second for the layout the scan
    # returns (they can differ on several devices), which every timed call then reuses.
    states = {k: jax.block_until_ready(run(run(state, 1), 2)) for k, (run, state) in layers.items()}
    calls = dict.fromkeys(layers, 3)  # each call's key, so that no two calls of a layer step the same actions

    def timer(name):
        def advance():
            states[name] = jax.block_until_ready(layers[name][0](states[name], calls[name]))
            calls[name] += 1

        return stopwatch(advance)

    seconds = {k: np.array(v) for k, v in interleaved_seconds({k: timer(k) for k in layers}, args.rounds).items()}
    steps = NUM_ENVS * args.steps
    brax = seconds["brax_training_wrap"]
    modes = (*brax_env.RESET_MODES, "pool_per_device")
    result = {"benchmark": "env_layer", "env": args.env, "backend": args.backend, "num_envs": NUM_ENVS,
              "steps": args.steps, "rounds": args.rounds, "host_devices": devices,
              "env_steps_per_s": {k: steps / v.min() for k, v in seconds.items()},
              "env_steps_per_s_median": {k: steps / float(np.median(v)) for k, v in seconds.items()},
              **{f"{mode}_vs_brax": brax.min() / seconds[f"ours_{mode}"].min() for mode in modes},
              **{f"{mode}_vs_brax_median": float(np.median(brax / seconds[f"ours_{mode}"])) for mode in modes},
              "per_device_vs_pool_median": float(np.median(seconds["ours_pool"] / seconds["ours_pool_per_device"]))}
    print(json.dumps(result))


if __name__ == "__main__":
    main()
