"""The massively vectorised path on one accelerator: Brax ant (``--env``) at large ``num_envs`` (default 1024 and
4096) on the generalized and MJX backends, each trainer given the same wall-clock budget (compilation and
evaluation included), as ``wall_clock.py`` gives it on a CPU at 64 environments.

The trainers (``TRAINERS``), each sized for N environments:

- ``susacer``: the README's command (``env=ant``: the embedded defaults with ant's tuned settings) sized by the rule
  of docs/benchmarks.md ("Sizing at large num_envs", :func:`sized_overrides`). With r = N / 64 (the defaults'
  ``num_envs``): ``algo.buffer_size``, ``algo.learning_starts``, ``algo.te``, ``total_timesteps`` and
  ``eval.interval``, all counted in env steps over every environment, times r, so that each environment keeps the
  defaults' replay age, warm-up, sustain schedule, budget and evaluation spacing in its own steps;
  ``algo.batch_size`` times r and ``algo.updates_per_step`` over r, so that a vector step still takes 4 gradient
  steps and an env step still feeds 16 sampled windows into them. Step sizes, n, E_0 and the networks as they are.
- ``ppo``: our PPO (``env=ant algo=ppo``) at ``wall_clock.py``'s budget (``--ppo-steps`` at 64 environments, an
  evaluation every 2.5e5), sized by the same rule: ``total_timesteps`` and ``eval.interval`` times r, and
  ``algo.minibatch_size`` times r, so that each rollout of N x 32 steps is still cut into 8 minibatches.
- ``brax_ppo``: ``brax.training.agents.ppo.train`` with the settings Brax publishes for ant (its training notebook,
  ``wall_clock.BRAX_PPO_ANT``: 4096 environments, batch 2048, 5e7 env steps), scaled by N / 4096 where N differs
  (``num_envs``, ``batch_size``, ``num_timesteps``: a batch keeps its steps per environment, a run its vector
  steps). Evaluation as in ``wall_clock.py``: 5 mean-action episodes, 25 evaluations per run.

Every run (backend, N, trainer, seed) runs in a process of its own (the script calls itself with ``--cell``), so
that its peak memory, its compile time and a failure to allocate belong to that run alone; the runs take turns,
one at a time, the trainers' order rotating from seed to seed. Per run, the script reports:

- ``env_steps_per_s``: env steps per wall second from the second evaluation to the last (evaluations included;
  the first interval, which holds ours' warm-up and Brax's compilation, left out); null with fewer than three;
- ``return_at_budget`` and ``best_return``: the last evaluation at or before the budget, the best within it;
- ``peak_device_bytes`` and ``device_bytes_limit``: the device's ``memory_stats()`` at the end (null on a CPU,
  which reports none);
- ``compile_s``: seconds XLA spent compiling (or fetching from the persistent cache, ``compile_cache_hits`` says
  how often) during the run, from ``jax.monitoring``; ``first_eval_s``: wall seconds to the first evaluation
  (building, tracing, compiling and the evaluation at step 0);
- ``error``: the one line a run stopped with (a replay that cannot fit the device stops before compiling, naming
  ``algo.buffer_size`` and the bytes it needs), else null.

It writes ``--out/<backend>-<N>envs/<env>-<trainer>-seed<k>-<budget>s.csv`` (``wall_clock.py``'s columns: wall_s,
env_steps, return, x_velocity; ``wall_clock.py --report-only --out THAT_FOLDER --envs ant --trainers ...
--budget-s B --seeds ...`` draws and tables them, its labels naming the 64-env settings), a ``.json`` of the run's
figures beside it, and ``wall_clock_<env>_<budget>s.png`` in each folder; a run whose files exist is not run again
(delete them to rerun). At the end it prints one JSON line with every run's figures. ``--tiny`` runs the same path
at a size that a CPU test finishes in seconds (episodes of 50 steps, hidden layers of 16, a few evaluations; the
budget then rarely binds): its figures measure nothing.

    PYTHONPATH=. python benchmarks/gpu.py [--env-sizes 1024 4096] [--backends generalized mjx] [--budget-s 300]
        [--trainers susacer ppo brax_ppo] [--seeds 0] [--env ant] [--ppo-steps 6000000] [--timeout-s S]
        [--out benchmarks/results/gpu] [--tiny]
"""

import argparse
import functools
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import wall_clock
from measure import import_brax, log, provenance

TRAINERS = ("susacer", "ppo", "brax_ppo")
BACKENDS = ("generalized", "mjx")
BRAX_PPO_ANT_STEPS = 50_000_000  # num_timesteps of Brax's published ant settings, at its 4096 environments
COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"
CACHE_HIT_EVENT = "/jax/compilation_cache/cache_hits"
# --tiny: what makes a run take seconds on a CPU (appended after the sizing rule's settings).
TINY_EPISODE = 50
TINY_HIDDEN = 16


# --- the sizing rule -----------------------------------------------------------------------------------------------


def sized_overrides(trainer: str, base, num_envs: int, ppo_steps: int) -> list[str]:
    """Our trainer's config overrides for ``num_envs`` environments, from ``base``, the composed config at its
    embedded ``num_envs`` (64): every setting counted in env steps over all environments times r = num_envs /
    base.num_envs (kept per environment), the minibatch times r with the gradient steps per vector step kept
    (docs/benchmarks.md, "Sizing at large num_envs"). At r = 1 it gives ``base``'s own values."""
    r = num_envs / base.num_envs
    algo = base.algo
    if trainer == "susacer":
        return [f"num_envs={num_envs}", f"algo.buffer_size={round(algo.buffer_size * r)}",
                f"algo.learning_starts={round(algo.learning_starts * r)}", f"algo.te={round(algo.te * r)}",
                f"algo.batch_size={round(algo.batch_size * r)}", f"algo.updates_per_step={algo.updates_per_step / r!r}",
                f"total_timesteps={round(base.total_timesteps * r)}", f"eval.interval={round(base.eval.interval * r)}"]
    if trainer == "ppo":
        return ["algo=ppo", f"num_envs={num_envs}", f"algo.minibatch_size={round(algo.minibatch_size * r)}",
                f"total_timesteps={round(ppo_steps * r)}", f"eval.interval={round(wall_clock.PPO_EVAL_INTERVAL * r)}"]
    raise ValueError(f"trainer={trainer!r} is not one of ours: susacer, ppo")


def brax_ppo_settings(num_envs: int, tiny: bool = False) -> dict:
    """Brax's published ant PPO settings (``BRAX_PPO_ANT``, ``BRAX_PPO_ANT_STEPS``, episodes of 1000 steps) scaled
    from its 4096 environments to ``num_envs``: environments, batch and env steps by num_envs / 4096. ``tiny``:
    four training steps, episodes of 50 steps, hidden layers of 16 (``hidden``; Brax's own networks otherwise)."""
    published = wall_clock.BRAX_PPO_ANT
    s = num_envs / published["num_envs"]
    settings = dict(published, num_envs=num_envs, batch_size=max(1, round(published["batch_size"] * s)),
                    num_timesteps=round(BRAX_PPO_ANT_STEPS * s), episode_length=1000, num_evals=wall_clock.BRAX_EVALS)
    if tiny:
        per_training_step = settings["batch_size"] * settings["num_minibatches"] * settings["unroll_length"]
        settings.update(num_timesteps=4 * per_training_step, episode_length=TINY_EPISODE, num_evals=3,
                        hidden=TINY_HIDDEN)
    return settings


def base_config(env_name: str, trainer: str):
    """The composed config of our trainer on ``env_name`` at its embedded defaults (what the sizing rule scales)."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=wall_clock.CONFIG_DIR, version_base="1.3"):
        return compose("config", overrides=[f"env={env_name}", *(["algo=ppo"] if trainer == "ppo" else [])])


def merged(*override_lists: list[str]) -> list[str]:
    """The overrides of every list, a later list's value of a key replacing an earlier one's."""
    by_key = {}
    for overrides in override_lists:
        for override in overrides:
            by_key.pop(override.split("=", 1)[0], None)  # re-inserted last: the order shows what replaced what
            by_key[override.split("=", 1)[0]] = override
    return list(by_key.values())


def tiny_overrides(trainer: str, num_envs: int) -> list[str]:
    """--tiny for our trainers: three evaluation intervals of 32 vector steps, short episodes, small networks."""
    common = [f"env.episode_length={TINY_EPISODE}", "eval.episodes=2",
              f"algo.hidden_sizes=[{TINY_HIDDEN},{TINY_HIDDEN}]", f"total_timesteps={num_envs * 96}",
              f"eval.interval={num_envs * 32}"]
    return common + ([f"algo.learning_starts={num_envs * 10}"] if trainer == "susacer" else ["algo.epochs=2"])


# --- one run, in its own process -------------------------------------------------------------------------------------


def steps_per_s_while_learning(rows: np.ndarray) -> float | None:
    """Env steps per wall second from the second evaluation to the last (None with fewer than three)."""
    if len(rows) < 3 or rows[-1, 0] <= rows[1, 0]:
        return None
    return float((rows[-1, 1] - rows[1, 1]) / (rows[-1, 0] - rows[1, 0]))


def finite(value: float) -> float | None:
    """``value``, or None (JSON's null) where it is NaN or infinite: no evaluation within the budget."""
    return float(value) if math.isfinite(value) else None


def run_brax_ppo(env_name: str, backend: str, seed: int, settings: dict, clock: wall_clock.Clock) -> None:
    """Brax's PPO with ``settings`` (:func:`brax_ppo_settings`) on Brax's ``env_name`` with ``backend``, stopped at
    the budget; evaluated on 5 mean-action episodes."""
    from against_brax import stand_in_device_put_replicated
    from brax import envs as brax_envs
    from brax.training.agents.ppo import networks as ppo_networks
    from brax.training.agents.ppo import train as brax_train

    settings = dict(settings)
    if "hidden" in settings:
        hidden = (settings.pop("hidden"),) * 2
        settings["network_factory"] = functools.partial(ppo_networks.make_ppo_networks,
                                                        policy_hidden_layer_sizes=hidden,
                                                        value_hidden_layer_sizes=hidden)
    stand_in_device_put_replicated(brax_train.train)

    def progress(step: int, metrics) -> None:
        length = max(float(metrics.get("eval/avg_episode_length", 1.0)), 1.0)
        # Brax's evaluator sums each metric over an episode: per step, as ours reports it.
        clock.record(step, float(metrics["eval/episode_reward"]),
                     float(metrics.get("eval/episode_x_velocity", math.nan)) / length)

    try:
        brax_train.train(environment=brax_envs.get_environment(env_name, backend=backend), seed=seed, num_eval_envs=5,
                         deterministic_eval=True, progress_fn=progress, **settings)
    except wall_clock.BudgetSpent:
        pass


def run_cell(backend: str, num_envs: int, trainer: str, seed: int, args) -> dict:
    """One run in this process: its figures (and, through ``clock``, its CSV rows)."""
    import jax

    import envs
    from susacer_jax.config import ConfigError

    import_brax()
    envs.enable_compilation_cache()
    compiling = {"compile_s": 0.0, "compile_cache_hits": 0}

    def on_duration(event: str, duration: float, **_) -> None:
        if event == COMPILE_EVENT:
            compiling["compile_s"] += duration

    def on_event(event: str, **_) -> None:
        if event == CACHE_HIT_EVENT:
            compiling["compile_cache_hits"] += 1

    if trainer == "brax_ppo":
        settings = brax_ppo_settings(num_envs, args.tiny)
    else:
        sized = sized_overrides(trainer, base_config(args.env, trainer), num_envs, args.ppo_steps)
        settings = {"overrides": merged([f"env.backend={backend}"], sized,
                                        tiny_overrides(trainer, num_envs) if args.tiny else [])}
    clock = wall_clock.Clock(args.budget_s)
    error = None
    jax.monitoring.register_event_duration_secs_listener(on_duration)
    jax.monitoring.register_event_listener(on_event)
    try:
        if trainer == "brax_ppo":
            run_brax_ppo(args.env, backend, seed, settings, clock)
        else:
            wall_clock.run_ours(args.env, seed, settings["overrides"], clock)
    except ConfigError as failure:  # e.g. a replay that cannot fit the device
        error = str(failure)
    except Exception as failure:  # noqa: BLE001 -- an allocation failure on the device is a result, kept as one line
        error = f"{type(failure).__name__}: {str(failure).splitlines()[0] if str(failure) else ''}"
    finally:
        jax.monitoring.unregister_event_duration_listener(on_duration)
        jax.monitoring.unregister_event_listener(on_event)
    rows = np.array(clock.rows, dtype=np.float64).reshape(-1, 4)
    stats = jax.devices()[0].memory_stats() or {}
    device = jax.devices()[0]
    figures = {
        "backend": backend, "num_envs": num_envs, "trainer": trainer, "seed": seed,
        "device": f"{device.platform}: {device.device_kind}", "devices": len(jax.devices()),
        "env_steps_per_s": steps_per_s_while_learning(rows),
        "return_at_budget": finite(wall_clock.at_budget(rows, args.budget_s)[2]) if len(rows) else None,
        "best_return": finite(wall_clock.best_within(rows, args.budget_s)) if len(rows) else None,
        "env_steps": int(rows[-1, 1]) if len(rows) else 0, "wall_s": float(rows[-1, 0]) if len(rows) else None,
        "evaluations": len(rows), "first_eval_s": float(rows[0, 0]) if len(rows) else None,
        **{k: round(v, 2) if isinstance(v, float) else v for k, v in compiling.items()},
        "peak_device_bytes": stats.get("peak_bytes_in_use"), "device_bytes_limit": stats.get("bytes_limit"),
        "error": error, "settings": settings,
    }
    if len(rows):
        wall_clock.write_run(cell_path(args, backend, num_envs, trainer, seed).with_suffix(".csv"), clock.rows)
    return figures


# --- the benchmark ----------------------------------------------------------------------------------------------------


def folder(args, backend: str, num_envs: int) -> Path:
    return Path(args.out) / f"{backend}-{num_envs}envs"


def cell_path(args, backend: str, num_envs: int, trainer: str, seed: int) -> Path:
    """The run's figures (.json); its CSV is the same path with .csv, as wall_clock.py names it."""
    where = folder(args, backend, num_envs)
    return wall_clock.run_path(where, args.env, trainer, seed, args.budget_s).with_suffix(".json")


def shared_argv(args) -> list[str]:
    """The flags a run's own process takes from this one."""
    return ["--env", args.env, "--budget-s", repr(args.budget_s), "--out", args.out, "--ppo-steps",
            str(args.ppo_steps), *(["--tiny"] if args.tiny else [])]


def run_in_process(backend: str, num_envs: int, trainer: str, seed: int, args) -> dict:
    """Run one cell in a process of its own (its progress on this one's stderr); its figures, or an error line
    where the process died or ran out of time (then nothing is stored: a later call runs it again)."""
    command = [sys.executable, str(Path(__file__).resolve()), *shared_argv(args), "--cell", backend, str(num_envs),
               trainer, str(seed)]
    timeout = args.timeout_s or args.budget_s + 900
    log(f"{args.env} {backend} {num_envs} envs {trainer} seed {seed}: {args.budget_s:g} s")
    start = time.perf_counter()
    try:
        done = subprocess.run(command, stdout=sys.stderr, timeout=timeout)  # stdout keeps the JSON line alone
    except subprocess.TimeoutExpired:
        error = f"timed out after {timeout:g} s"
    else:
        path = cell_path(args, backend, num_envs, trainer, seed)
        if done.returncode == 0 and path.is_file():
            return json.loads(path.read_text())
        error = f"its process ended with exit status {done.returncode} (its stderr says why)"
    log(f"  {error} ({time.perf_counter() - start:.0f} s)")
    return {"backend": backend, "num_envs": num_envs, "trainer": trainer, "seed": seed, "error": error}


def draw(args) -> None:
    """wall_clock.py's curves for every (backend, N) folder with stored runs."""
    for backend in args.backends:
        for num_envs in args.env_sizes:
            where = folder(args, backend, num_envs)
            paths = {t: [wall_clock.run_path(where, args.env, t, seed, args.budget_s) for seed in args.seeds]
                     for t in args.trainers}
            runs = {t: [wall_clock.read_run(p) for p in found if p.is_file()] for t, found in paths.items()}
            if any(runs.values()):
                wall_clock.plot(args.env, runs, args.budget_s, where / f"wall_clock_{args.env}_{args.budget_s:g}s.png")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="ant", help="Brax env (default ant; others take ant's Brax PPO settings)")
    parser.add_argument("--env-sizes", nargs="+", type=int, default=[1024, 4096], help="num_envs of each run")
    parser.add_argument("--backends", nargs="+", default=list(BACKENDS), choices=BACKENDS)
    parser.add_argument("--trainers", nargs="+", default=list(TRAINERS), choices=TRAINERS)
    parser.add_argument("--budget-s", type=float, default=300.0, help="wall-clock budget per run (default 300)")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--ppo-steps", type=int, default=6_000_000,
                        help="our PPO's env steps at 64 environments, scaled by the rule (default 6e6)")
    parser.add_argument("--out", default="benchmarks/results/gpu")
    parser.add_argument("--timeout-s", type=float, default=None,
                        help="longest wall time of one run's process (default: the budget + 900 s)")
    parser.add_argument("--tiny", action="store_true", help="seconds per run on a CPU (the CPU test): figures "
                                                            "measure nothing")
    parser.add_argument("--cell", nargs=4, metavar=("BACKEND", "NUM_ENVS", "TRAINER", "SEED"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.budget_s <= 0:
        parser.error(f"--budget-s must be > 0, got {args.budget_s}")
    if any(n < 2 or n % 2 for n in args.env_sizes):
        parser.error(f"--env-sizes must be even integers >= 2 (Brax's PPO batch is num_envs / 2), got {args.env_sizes}")
    if args.cell:
        backend, num_envs, trainer, seed = args.cell
        figures = run_cell(backend, int(num_envs), trainer, int(seed), args)
        from susacer_jax.files import write_atomic

        write_atomic(cell_path(args, backend, int(num_envs), trainer, int(seed)), json.dumps(figures) + "\n")
        return 0
    runs = []
    for index, seed in enumerate(args.seeds):
        order = args.trainers[index % len(args.trainers):] + args.trainers[: index % len(args.trainers)]
        for backend in args.backends:
            for num_envs in args.env_sizes:
                folder(args, backend, num_envs).mkdir(parents=True, exist_ok=True)
                for trainer in order:
                    path = cell_path(args, backend, num_envs, trainer, seed)
                    done_before = path.is_file()  # finished in an earlier call
                    runs.append(json.loads(path.read_text()) if done_before else
                                run_in_process(backend, num_envs, trainer, seed, args))
    draw(args)
    print(json.dumps({"benchmark": "gpu", **provenance(), "env": args.env, "budget_s": args.budget_s,
                      "seeds": args.seeds, "tiny": args.tiny, "runs": runs}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
