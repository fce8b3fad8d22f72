"""The environment step: our Brax env layer against Brax's own wrapper, every Brax backend, and SusACER's
collection step against the raw physics.

Three measurements, each printing one JSON line (progress goes to stderr):

``layers``: our layer (envs/brax_env.py) with reset mode ``pool`` (the default), ``cond`` and ``where``; ours
(``pool``) with each device stepping its own environments for the whole scan (``ours_pool_per_device``:
``sharding.per_device``, as the trainers step it); ``brax.envs.training.wrap`` (EpisodeWrapper + VmapWrapper +
AutoResetWrapper, as Brax's PPO/SAC trainers use it); and our bare vmapped Brax step with no episode handling at
all (a bound, not a usable env). Per layer: 64 envs, ``--steps`` vector steps of clipped standard-normal actions as
one jitted ``lax.scan``, timed in alternating rounds (the order rotating) after a warm-up, so that all layers see
the same stretch of the machine. Figures: env steps/s of each (best and median over the rounds), and ours / Brax
per reset mode (best against best, and the median of each round's ratio). With several CPU devices
(``--host-devices``, default one per core, as ``train.py`` runs), each layer runs as its trainer runs it: ours
split over the devices (``spread``: the physics split, what an agent reads gathered whole every step), the bare
step on the split physics with nothing gathered, and Brax's wrapper under ``jax.pmap`` with 64 / devices envs per
device (as Brax's trainers pmap it; nothing moves between devices until the scan ends).

``backends``: env steps/s of every Brax backend for each env, ``jax.lax.scan`` over ``VecEnv.step`` with zero
actions (one device). Per (env, backend): construction time (``make_vec_env``), compile time of the jitted reset and
of the scanned rollout (first call, compile included), and steps/s = num_envs * steps / seconds per rollout (best
and median over ``--repeats`` calls). A backend that fails gets {"error": "..."} instead. The persistent
compilation cache is left off, so compile times are cold. ``--reset-mode`` and ``--episode-length 1`` (every env
ends at every step) compare the reset modes.

``collect``: SusACER's collect step (actor forward + Gaussian draw + sustain decision, vmapped, + env step with
auto-reset + replay add, no learning) against the raw vmapped Brax step (no auto-reset, no bookkeeping) on the same
env, backend and num_envs (one device), both as ``lax.scan`` over ``--steps`` vector steps inside one jit. A Brax
step's cost depends on the state it steps (contacts), so the raw step replays the very actions the collect step
executed (recorded in a first collect pass, clipped to [-1, 1] as the env does), from the same start: both sides
simulate the same kind of motion. Beside it: the raw step with zero actions, and our env layer's ``env.step``
(auto-reset included) on the same actions (the raw step never resets, so its fallen bodies keep touching the
floor; only the env layer steps the same states as collect). Calls alternate between the sides, ``--rounds``
times, and each side's best is kept. Target: collect / raw >= 0.85.

    PYTHONPATH=. python benchmarks/env_layer.py layers [--env hopper] [--backend generalized] [--steps 64]
                                                       [--rounds 8] [--host-devices N]
    PYTHONPATH=. python benchmarks/env_layer.py backends [--envs ant hopper] [--backends mjx generalized]
                                                         [--num-envs 64] [--steps 100] [--repeats 5]
                                                         [--episode-length 1000] [--reset-mode cond]
    PYTHONPATH=. python benchmarks/env_layer.py collect [--env hopper] [--backend generalized] [--num-envs 64]
                                                        [--steps 200] [--rounds 10]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from measure import import_brax, interleaved_seconds, log, provenance, stopwatch, use_host_devices

import envs
from envs import brax_env, sharding

NUM_ENVS = 64


# Reset strategies measured against training's (brax_env.POOL, "pool"); tests/test_envs.py checks that all three
# give the same trajectories. "cond": compute the batched reset only on steps where some env ended (a real lax.cond
# at the batch level; inside a vmap it would turn into a select and always run). "where": always compute the reset
# and select it per env. On a CPU "cond" was never slower than "where", even when every env ends at every step;
# on a GPU, XLA may read the predicate back to the host to pick the branch, so "where" may win there.
def _no_pool(slot_keys, next_starts):
    return None


def _cond_step(ended, stepped, state, next_starts):
    physics = jax.lax.cond(jnp.any(ended), lambda p: brax_env.select_envs(ended, next_starts(state.key), p),
                           lambda p: p, stepped)
    return physics, None


def _where_step(ended, stepped, state, next_starts):
    return brax_env.select_envs(ended, next_starts(state.key), stepped), None


RESTARTS = {"pool": brax_env.POOL, "cond": brax_env.Restart(_no_pool, _cond_step),
            "where": brax_env.Restart(_no_pool, _where_step)}
BENCH_ENVS = ("ant", "halfcheetah", "hopper", "walker2d")


# --- layers -------------------------------------------------------------------------------------------------------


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


def bare_step(name: str, backend: str):
    """The backend's batched step alone: no clipping, no auto-reset, no bookkeeping (physics [n, ...], action
    [n, act] -> physics): what the env layer above it costs is measured against it."""
    return jax.vmap(brax_env.jitted_physics(name, backend)[1])


def our_layer(name: str, backend: str, mode: str, steps: int, bare: bool = False):
    """(run(state, round) -> state, initial state) of our env with reset ``mode``, split over the devices; with
    ``bare``, its raw vmapped physics step instead (no episode handling, nothing gathered)."""
    env = brax_env.make_vec_env(name, backend, NUM_ENVS, 1000, spread=True, restart=RESTARTS[mode])
    step = bare_step(name, backend) if bare else (lambda state, action: env.step(state, action)[0])
    run = jax.jit(rollout(step, NUM_ENVS, env.action_size, steps), donate_argnums=0)
    state = jax.jit(env.reset)(jax.random.PRNGKey(1))
    return (lambda state, r: run(state, jax.random.PRNGKey(r))), state.physics if bare else state


def our_layer_per_device(name: str, backend: str, steps: int):
    """As :func:`our_layer` with reset ``pool``, but each device steps its own environments for the whole scan
    (``sharding.per_device`` with ``env.share``, as the trainers step it): the actions of all environments are
    drawn on every device, which takes its own rows, and nothing moves between the devices until the scan ends."""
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


def layers(args) -> dict:
    devices = jax.device_count()
    if NUM_ENVS % devices:
        raise SystemExit(f"error: --host-devices={devices} must divide the {NUM_ENVS} environments")
    envs.enable_compilation_cache()
    timed = {f"ours_{mode}": our_layer(args.env, args.backend, mode, args.steps) for mode in RESTARTS}
    timed["ours_pool_per_device"] = our_layer_per_device(args.env, args.backend, args.steps)
    timed["brax_training_wrap"] = brax_layer(args.env, args.backend, args.steps)
    timed["bare_step_no_reset"] = our_layer(args.env, args.backend, "pool", args.steps, bare=True)
    # Two warm-up calls: the first compiles for the initial state's layout, the second for the layout the scan
    # returns (they can differ on several devices), which every timed call then reuses.
    states = {k: jax.block_until_ready(run(run(state, 1), 2)) for k, (run, state) in timed.items()}
    calls = dict.fromkeys(timed, 3)  # each call's key, so that no two calls of a layer step the same actions

    def timer(name):
        def advance():
            states[name] = jax.block_until_ready(timed[name][0](states[name], calls[name]))
            calls[name] += 1

        return stopwatch(advance)

    seconds = {k: np.array(v) for k, v in interleaved_seconds({k: timer(k) for k in timed}, args.rounds).items()}
    steps = NUM_ENVS * args.steps
    brax = seconds["brax_training_wrap"]
    modes = (*RESTARTS, "pool_per_device")
    return {"benchmark": "env_layer", **provenance(), "env": args.env, "backend": args.backend,
            "num_envs": NUM_ENVS, "steps": args.steps, "rounds": args.rounds, "host_devices": devices,
            "env_steps_per_s": {k: steps / v.min() for k, v in seconds.items()},
            "env_steps_per_s_median": {k: steps / float(np.median(v)) for k, v in seconds.items()},
            **{f"{mode}_vs_brax": brax.min() / seconds[f"ours_{mode}"].min() for mode in modes},
            **{f"{mode}_vs_brax_median": float(np.median(brax / seconds[f"ours_{mode}"])) for mode in modes},
            "per_device_vs_pool_median": float(np.median(seconds["ours_pool"] / seconds["ours_pool_per_device"]))}


# --- backends -----------------------------------------------------------------------------------------------------


def one_backend(name: str, backend: str, num_envs: int, steps: int, repeats: int, episode_length: int,
                reset_mode: str) -> dict:
    t0 = time.perf_counter()
    venv = brax_env.make_vec_env(name, backend, num_envs, episode_length, restart=RESTARTS[reset_mode])
    construct_s = time.perf_counter() - t0

    zero_action = jnp.zeros((num_envs, venv.action_size), jnp.float32)

    def scan(state: envs.EnvState) -> tuple[envs.EnvState, jax.Array]:
        def body(state, _):
            state, result = venv.step(state, zero_action)
            return state, result.reward

        state, rewards = jax.lax.scan(body, state, length=steps)  # rewards: [steps, num_envs]
        return state, rewards.sum()

    reset = jax.jit(venv.reset)
    t0 = time.perf_counter()
    state = jax.block_until_ready(reset(jax.random.PRNGKey(0)))
    reset_compile_s = time.perf_counter() - t0

    scan = jax.jit(scan)
    t0 = time.perf_counter()
    state, _ = jax.block_until_ready(scan(state))
    compile_s = time.perf_counter() - t0

    run_s = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        state, _ = jax.block_until_ready(scan(state))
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


def backends(args) -> dict:
    results: dict[str, dict[str, dict]] = {}
    fastest: dict[str, str] = {}
    for name in args.envs:
        results[name] = {}
        for backend in args.backends:
            log(f"{name}/{backend} ...")
            try:
                results[name][backend] = one_backend(name, backend, args.num_envs, args.steps, args.repeats,
                                                     args.episode_length, args.reset_mode)
            except Exception as error:  # a failing backend is a result, not a crash
                results[name][backend] = {"error": f"{type(error).__name__}: {error}".splitlines()[0][:500]}
            log(f"{name}/{backend}: {results[name][backend]}")
        ok = {b: r["steps_per_s"] for b, r in results[name].items() if "steps_per_s" in r}
        if ok:
            fastest[name] = max(ok, key=ok.get)
    return {
        "bench": "env_backends",
        **provenance(),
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


# --- collect ------------------------------------------------------------------------------------------------------


def best_times(functions: dict[str, tuple[Callable, object]], rounds: int) -> dict[str, float]:
    """Best wall time (s) of each ``fn(arg)``, the calls alternating between the functions ``rounds`` times."""
    for fn, arg in functions.values():
        jax.block_until_ready(fn(arg))  # compile and warm up

    timers = {
        name: stopwatch(lambda fn=fn, arg=arg: jax.block_until_ready(fn(arg))) for name, (fn, arg) in functions.items()
    }
    return {name: min(seconds) for name, seconds in interleaved_seconds(timers, rounds).items()}


def collect(args) -> dict:
    from susacer_jax.algos.acer import AcerConfig, make_acer, make_hyper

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

    collect_only = jax.jit(lambda s: collect_scan(s)[0])
    executed = jax.jit(collect_scan)(state)[1]  # [steps, num_envs, action_size]
    zero_action = jnp.zeros((env.num_envs, env.action_size))
    raw_step = bare_step(env.name, env.backend)

    @jax.jit
    def raw(physics):
        return jax.lax.scan(lambda p, action: (raw_step(p, action), None), physics, executed)[0]

    @jax.jit
    def raw_zero(physics):
        return jax.lax.scan(lambda p, _: (raw_step(p, zero_action), None), physics, None, length=args.steps)[0]

    @jax.jit
    def env_layer(env_state):
        return jax.lax.scan(lambda s, action: (env.step(s, action)[0], None), env_state, executed)[0]

    physics = state.env_state.physics
    sides = {
        "raw": (raw, physics),
        "raw_zero": (raw_zero, physics),
        "env_layer": (env_layer, state.env_state),
        "collect": (collect_only, state),
    }
    best = best_times(sides, args.rounds)
    env_steps = args.steps * env.num_envs
    return {
        "benchmark": "rollout", **provenance(),
        "env": env.name, "backend": env.backend, "num_envs": env.num_envs,
        "raw_env_steps_per_s": env_steps / best["raw"], "collect_env_steps_per_s": env_steps / best["collect"],
        "ratio": best["raw"] / best["collect"],
        "raw_zero_action_env_steps_per_s": env_steps / best["raw_zero"],
        "ratio_to_zero_action_raw": best["raw_zero"] / best["collect"],
        "env_layer_env_steps_per_s": env_steps / best["env_layer"],
        "ratio_to_env_layer": best["env_layer"] / best["collect"],
        "target_ratio": 0.85,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parts = parser.add_subparsers(dest="part", required=True)

    p = parts.add_parser("layers", help="our env layer against Brax's training wrapper and the bare step")
    p.add_argument("--env", default="hopper")
    p.add_argument("--backend", default="generalized")
    p.add_argument("--steps", type=int, default=64)
    p.add_argument("--rounds", type=int, default=8)
    p.add_argument("--host-devices", type=int, default=sharding.core_count(),
                   help="CPU devices of this process (default: one per core, as the trainer runs)")

    p = parts.add_parser("backends", help="every Brax backend per env, zero actions")
    p.add_argument("--envs", nargs="+", default=list(BENCH_ENVS), choices=envs.ENV_NAMES)
    p.add_argument("--backends", nargs="+", default=list(envs.BACKENDS), choices=envs.BACKENDS)
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--steps", type=int, default=100, help="env steps per scanned rollout")
    p.add_argument("--repeats", type=int, default=5, help="timed rollouts after the compiling one")
    p.add_argument("--episode-length", type=int, default=1000, help="1 makes every step reset every env (worst case)")
    p.add_argument("--reset-mode", default="cond", choices=list(RESTARTS))

    p = parts.add_parser("collect", help="SusACER's collection step against the raw Brax step")
    p.add_argument("--env", default="hopper")
    p.add_argument("--backend", default="generalized")
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--rounds", type=int, default=10)

    args = parser.parse_args(argv)
    if args.part == "layers":
        use_host_devices(args.host_devices)  # before anything starts JAX's backend
    import_brax()
    print(json.dumps({"layers": layers, "backends": backends, "collect": collect}[args.part](args)), flush=True)


if __name__ == "__main__":
    main()
