"""What a sustain schedule costs per env step: ACER and SusACER's three schedules (``algo.schedule`` linear,
population, bandit) at the flagship's settings, their compiled training chunks timed side by side.

The schedule sweeps (``susacer_jax/configs/sweep/schedules.yaml``) compare the schedules at equal env steps and at
equal wall time. Their programs do not run under one load (a sitting's other runs share the cores), so their own
wall times cannot be set side by side; this benchmark measures instead what each schedule's training costs per env
step on one machine at one moment, and the schedules' ratios carry that comparison: a schedule at parity with
another (within about 5% on this noisy machine) is compared at equal wall time as at equal env steps.

Each schedule is one run of the README's first command (``env=<env>``, the embedded defaults: 64 environments, the
env's tuned defaults) with ``algo.schedule`` or ``algo=acer`` set, built as the trainer builds it
(``run.programs.single_program``: compiled ahead of time, the physics split over ``--host-devices`` CPU devices, as
the CLI sets up). Every run is first trained past ``algo.learning_starts`` (the chunks before it collect without
updating), then its chunks of ``--chunk-steps`` env steps are timed in alternating rounds, the order rotating
(``measure.interleaved_seconds``), so that every schedule samples the same stretch of the machine. The bandit's
bookkeeping runs at episode ends, so a chunk must hold several of them: its default of 3.2e4 env steps is 500
steps of each of the 64 environments.

Prints one JSON line: env steps/s per schedule (best round and median), and each schedule's rate over the linear
schedule's and over ACER's (best against best).

    PYTHONPATH=. python benchmarks/schedules.py [--env hopper] [--chunk-steps 32000] [--rounds 5]
        [--host-devices 2]
"""

import argparse
import json
import statistics

from measure import interleaved_seconds, log, provenance, stopwatch, use_host_devices

SCHEDULES = {"acer": ["algo=acer"], "linear": [], "population": ["algo.schedule=population"],
             "bandit": ["algo.schedule=bandit"]}


def build(env: str, overrides: list[str], chunk_steps: int):
    """The compiled program of one run (``single_program``), trained past its learning start, and a timer of one
    chunk that carries the state from call to call."""
    from hydra import compose, initialize_config_dir

    from susacer_jax.paths import config_dir
    from susacer_jax.run.plan import plan_run
    from susacer_jax.run.programs import single_program

    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose("config", overrides=[f"env={env}", *overrides, f"eval.interval={chunk_steps}",
                                           "logger.progress=false"])
    plan = plan_run(cfg)
    program = single_program(cfg, plan)
    holder = {"state": program.state}

    def one_chunk() -> None:
        holder["state"], _ = program.chunk(holder["state"])  # metrics come back as numpy: the chunk has finished

    learning_starts = int(cfg.algo.learning_starts)
    for _ in range(learning_starts // plan.steps_per_chunk + 1):  # past the collecting-only chunks
        one_chunk()
    return plan, program.compile_s, one_chunk


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="hopper")
    parser.add_argument("--chunk-steps", type=int, default=32_000)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--host-devices", type=int, default=2)
    parser.add_argument("--schedules", nargs="+", default=list(SCHEDULES), choices=list(SCHEDULES))
    args = parser.parse_args()
    if args.chunk_steps < 1 or args.rounds < 1:
        raise SystemExit(f"error: --chunk-steps={args.chunk_steps} and --rounds={args.rounds} must be >= 1")
    devices = use_host_devices(args.host_devices)

    timers, steps, compile_s = {}, {}, {}
    for name in args.schedules:
        log(f"schedules: building {name} on {args.env}")
        plan, compile_s[name], one_chunk = build(args.env, SCHEDULES[name], args.chunk_steps)
        steps[name] = plan.steps_per_chunk

        timers[name] = stopwatch(one_chunk)
    log(f"schedules: timing {args.rounds} rounds of one chunk each")
    seconds = interleaved_seconds(timers, args.rounds)
    best = {name: steps[name] / min(s) for name, s in seconds.items()}
    median = {name: steps[name] / statistics.median(s) for name, s in seconds.items()}
    result = {
        "benchmark": "schedules", **provenance(), "env": args.env, "host_devices": devices,
        "chunk_env_steps": steps, "rounds": args.rounds,
        "env_steps_per_s": {k: round(v, 1) for k, v in best.items()},
        "env_steps_per_s_median": {k: round(v, 1) for k, v in median.items()},
        "compile_s": {k: round(v, 1) for k, v in compile_s.items()},
    }
    for base in ("linear", "acer"):
        if base in best:
            result[f"over_{base}"] = {k: round(v / best[base], 3) for k, v in best.items() if k != base}
    print(json.dumps(result))


if __name__ == "__main__":
    main()
