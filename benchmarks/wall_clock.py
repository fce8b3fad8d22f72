"""Return against wall time: the project's default SusACER run, the project's PPO, and Brax's own PPO and SAC
trainers, each given the same wall-clock budget (compilation and evaluation included), on Brax ant and hopper at
the project's default backend for each (``envs.DEFAULT_BACKEND``).

The trainers (``TRAINERS``):

- ``susacer``: the README's first command, ``python -m susacer_jax.train env=<env>``, the embedded defaults as they
  are (its budget of ``total_timesteps`` env steps may end before the wall-clock budget: its return at the budget is
  then its final one).
- ``ppo``: the same command with ``algo=ppo``, ``total_timesteps`` and ``eval.interval`` sized for a 15-minute run on
  2 CPU cores (``--ppo-steps``, default 6e6 steps, an evaluation every 2.5e5).
- ``brax_ppo``: ``brax.training.agents.ppo.train`` with the settings Brax publishes for ant (its training notebook):
  reward scaling 10, observation normalisation, unroll 5, 32 minibatches, 4 updates per batch, discount 0.97,
  learning rate 3e-4, entropy cost 1e-2, 4096 environments, batch 2048. Scaled to this CPU: 256 environments and
  batch 128 (both / 16, so a batch still holds 80 steps per environment), ``--ppo-steps`` env steps. Brax publishes
  no PPO settings for hopper; hopper takes the ant settings.
- ``brax_sac``: ``brax.training.agents.sac.train`` with the settings Brax publishes for hopper: reward scaling 30,
  observation normalisation, discount 0.997, learning rate 6e-4, 128 environments, batch 512, 64 gradient steps
  per vector step, replay 1048576, learning after 8192 steps. Not scaled (128 environments run on a CPU).
  ``--sac-steps`` env steps (default 1e6). Brax publishes no SAC settings for ant; ant takes the hopper settings.

Changed for all Brax runs, so that every trainer is measured alike: evaluation on 5 episodes with the mean action
(``num_eval_envs=5``, ``deterministic_eval=True``; Brax's defaults are 128 sampled episodes), about 25 evaluations
per run. Every trainer runs in one process with ``--host-devices`` CPU devices (default 2, as the CLI gives one per
core): ours splits its environments over them, Brax's trainers pmap over them.

The runs take turns on the machine: one run at a time, seed by seed, the trainers' order rotating from seed to
seed. A run stops at its first evaluation at or after the budget (ours and Brax's trainers take a progress callback
after every evaluation). Each finished run writes ``--out/<env>-<trainer>-seed<k>-<budget>s.csv`` (one row per
evaluation: wall seconds since the trainer was called, env steps, return, mean forward velocity per step), so a
benchmark stopped between runs goes on where it stopped when called again (``--report-only`` runs nothing and
reports the runs stored so far). At the end it writes ``wall_clock_<env>_<budget>s.png`` (the mean over seeds of
the return at each moment, the last evaluation so far, with the seeds' range as a band, dotted once every seed's
run has ended), ``wall_clock_<env>_<budget>s.md`` (the per-seed table of docs/benchmarks.md: each trainer's return
at the budget, best, final / best, forward velocity, first evaluation above a threshold, env steps) and prints one
JSON line: per env and trainer the return and forward velocity at the budget and the
best return within it (means over seeds), and ours over each of Brax's at the budget.

    PYTHONPATH=. python benchmarks/wall_clock.py [--budget-s 900] [--envs ant hopper] [--trainers ...]
        [--seeds 0 1 2] [--host-devices 2] [--out benchmarks/results/wall_clock] [--report-only]
"""

import argparse
import csv
import json
import math
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from measure import import_brax, log, provenance, use_host_devices

from susacer_jax.paths import config_dir

CONFIG_DIR = str(config_dir())
TRAINERS = ("susacer", "ppo", "brax_ppo", "brax_sac")
OURS, BRAX = ("susacer", "ppo"), ("brax_ppo", "brax_sac")
COLUMNS = ("wall_s", "env_steps", "return", "x_velocity")
PPO_EVAL_INTERVAL = 250_000
BRAX_EVALS = 25

BRAX_PPO_ANT = dict(reward_scaling=10.0, normalize_observations=True, action_repeat=1, unroll_length=5,
                    num_minibatches=32, num_updates_per_batch=4, discounting=0.97, learning_rate=3e-4,
                    entropy_cost=1e-2, num_envs=4096, batch_size=2048)
BRAX_PPO_SCALE = 16  # num_envs and batch_size divided by this on a CPU
BRAX_SAC_HOPPER = dict(reward_scaling=30.0, normalize_observations=True, action_repeat=1, discounting=0.997,
                       learning_rate=6e-4, num_envs=128, batch_size=512, grad_updates_per_step=64,
                       max_replay_size=1_048_576, min_replay_size=8192)


class BudgetSpent(Exception):
    """Raised from a progress callback to stop a trainer at the wall-clock budget."""


class Clock:
    """The wall-clock record of one run: (wall_s, env_steps, return, x_velocity) at every evaluation; ``stop``
    raises BudgetSpent from the first evaluation at or after the budget."""

    def __init__(self, budget_s: float):
        self.budget_s = budget_s
        self.start = time.perf_counter()
        self.rows: list[tuple[float, int, float, float]] = []

    def record(self, env_steps: int, ret: float, x_velocity: float) -> None:
        wall = time.perf_counter() - self.start
        self.rows.append((round(wall, 2), int(env_steps), float(ret), float(x_velocity)))
        log(f"  {wall:7.1f} s  step {env_steps:>9d}  return {ret:9.2f}  x vel {x_velocity:6.2f}")
        if wall >= self.budget_s:
            raise BudgetSpent


def run_ours(env_name: str, seed: int, overrides: list[str], clock: Clock) -> None:
    from hydra import compose, initialize_config_dir

    from susacer_jax.run.loop import train

    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("config", overrides=[f"env={env_name}", f"seed={seed}", *overrides, "logger.progress=false",
                                           "logger.tensorboard=false"])

    def progress(step: int, row: dict) -> None:
        clock.record(step, row["return_mean"], row.get("env_x_velocity", math.nan))

    with tempfile.TemporaryDirectory() as run_dir:
        try:
            train(cfg, run_dir, log=lambda *_: None, progress_fn=progress)
        except BudgetSpent:
            pass


def run_brax(env_name: str, seed: int, trainer: str, steps: int, clock: Clock) -> None:
    from against_brax import stand_in_device_put_replicated
    from brax import envs as brax_envs

    import envs

    if trainer == "brax_ppo":
        from brax.training.agents.ppo import train as brax_train

        settings = dict(BRAX_PPO_ANT, num_envs=BRAX_PPO_ANT["num_envs"] // BRAX_PPO_SCALE,
                        batch_size=BRAX_PPO_ANT["batch_size"] // BRAX_PPO_SCALE)
    else:
        from brax.training.agents.sac import train as brax_train

        settings = dict(BRAX_SAC_HOPPER)
    stand_in_device_put_replicated(brax_train.train)

    def progress(step: int, metrics) -> None:
        length = max(float(metrics.get("eval/avg_episode_length", 1.0)), 1.0)
        # Brax's evaluator sums each metric of the env's states over an episode: per step, as ours reports it.
        x_velocity = float(metrics.get("eval/episode_x_velocity", math.nan)) / length
        clock.record(step, float(metrics["eval/episode_reward"]), x_velocity)

    environment = brax_envs.get_environment(env_name, backend=envs.DEFAULT_BACKEND[env_name])
    try:
        brax_train.train(environment=environment, num_timesteps=steps, episode_length=1000, seed=seed,
                         num_evals=BRAX_EVALS, num_eval_envs=5, deterministic_eval=True, progress_fn=progress,
                         **settings)
    except BudgetSpent:
        pass


def trainer_runner(trainer: str, args) -> Callable[[str, int, Clock], None]:
    if trainer == "susacer":
        return lambda env_name, seed, clock: run_ours(env_name, seed, [], clock)
    if trainer == "ppo":
        overrides = ["algo=ppo", f"total_timesteps={args.ppo_steps}", f"eval.interval={PPO_EVAL_INTERVAL}"]
        return lambda env_name, seed, clock: run_ours(env_name, seed, overrides, clock)
    steps = args.ppo_steps if trainer == "brax_ppo" else args.sac_steps
    return lambda env_name, seed, clock: run_brax(env_name, seed, trainer, steps, clock)


# --- the record of each run, and what the benchmark reports from them -------------------------------------------


def run_path(out: Path, env_name: str, trainer: str, seed: int, budget_s: float) -> Path:
    """A run's file names its budget: runs stopped at another budget are never mixed in."""
    return out / f"{env_name}-{trainer}-seed{seed}-{budget_s:g}s.csv"


def write_run(path: Path, rows: list[tuple]) -> None:
    from susacer_jax.files import csv_text, write_atomic

    write_atomic(path, csv_text(COLUMNS, [dict(zip(COLUMNS, row, strict=True)) for row in rows]))


def read_run(path: Path) -> np.ndarray:
    """[evaluations, 4] float64: wall_s, env_steps, return, x_velocity."""
    with open(path, newline="") as f:
        return np.array([[float(r[c]) for c in COLUMNS] for r in csv.DictReader(f)], dtype=np.float64)


def at_budget(rows: np.ndarray, budget_s: float) -> np.ndarray:
    """The row of the last evaluation at or before ``budget_s`` (NaN where none was: still compiling)."""
    within = rows[rows[:, 0] <= budget_s]
    return within[-1] if len(within) else np.full(rows.shape[1], np.nan)


def best_within(rows: np.ndarray, budget_s: float) -> float:
    """The best return of the evaluations at or before ``budget_s`` (-inf where none was)."""
    return float(rows[rows[:, 0] <= budget_s, 2].max(initial=-np.inf))


def curve_on_grid(rows: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """The return at each wall time of ``grid``: that of the last evaluation so far (NaN before the first)."""
    index = np.searchsorted(rows[:, 0], grid, side="right") - 1
    return np.where(index >= 0, rows[np.maximum(index, 0), 2], np.nan)


def summarize(runs: dict[tuple[str, str], list[np.ndarray]], budget_s: float) -> dict:
    """{env: {trainer: figures, ..., "ratios": ours over Brax's at the budget}} from each run's rows."""
    result: dict = {}
    for (env_name, trainer), seed_rows in runs.items():
        if not seed_rows:
            continue
        ends = np.array([at_budget(rows, budget_s) for rows in seed_rows])
        result.setdefault(env_name, {})[trainer] = {
            "seeds": len(seed_rows),
            "return_at_budget": float(ends[:, 2].mean()),
            "return_at_budget_by_seed": ends[:, 2].round(2).tolist(),
            "best_return": float(np.mean([best_within(rows, budget_s) for rows in seed_rows])),
            "x_velocity_at_budget": float(ends[:, 3].mean()),
            "env_steps_at_budget": float(ends[:, 1].mean()),
        }
    for figures in result.values():
        if "ppo" in figures:
            figures["ppo"]["at_budget_over_best"] = figures["ppo"]["return_at_budget"] / figures["ppo"]["best_return"]
        figures["ratios"] = {f"{ours}/{brax}": figures[ours]["return_at_budget"] / figures[brax]["return_at_budget"]
                             for ours in OURS for brax in BRAX if ours in figures and brax in figures}
    return result


# The return a trained policy must pass for the table's "first above" column: ant's is the target of 2000;
# hopper's 1000 is the alive bonus of a whole episode, which a policy that stands collects.
FIRST_ABOVE = {"ant": 2000.0, "hopper": 1000.0}
LABELS = {"susacer": "the README's command", "ppo": "ours", "brax_ppo": "Brax's ant settings, scaled",
          "brax_sac": "Brax's hopper settings"}


def short_e(value: float) -> str:
    """6045696 -> '6.05e6', as the docs write env steps."""
    mantissa, exponent = f"{value:.2e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def first_above(rows: np.ndarray, threshold: float, budget_s: float) -> float:
    """Wall seconds of the first evaluation of a trained policy (env steps > 0) above ``threshold`` within the
    budget; NaN if none was."""
    hits = rows[(rows[:, 1] > 0) & (rows[:, 2] > threshold) & (rows[:, 0] <= budget_s)]
    return float(hits[0, 0]) if len(hits) else math.nan


def table(env_name: str, runs: dict[str, list[np.ndarray]], budget_s: float) -> str:
    """docs/benchmarks.md's per-seed table for one env: per trainer, each figure as seed / seed / seed, means in
    brackets (final / best: the mean of the finals over the mean of the bests)."""
    threshold = FIRST_ABOVE.get(env_name, 1000.0)

    def seeds(values, fmt):
        return " / ".join(fmt(v) for v in values)

    head = ["trainer", f"return at {budget_s:g} s", f"best within {budget_s:g} s", "final / best",
            "x velocity at the end", f"first above {threshold:g}", "env steps, at wall time"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for trainer, seed_rows in runs.items():
        if not seed_rows:
            continue
        ends = np.array([at_budget(rows, budget_s) for rows in seed_rows])
        bests = np.array([best_within(rows, budget_s) for rows in seed_rows])
        firsts = [first_above(rows, threshold, budget_s) for rows in seed_rows]
        cells = [
            f"`{trainer}` ({LABELS[trainer]})",
            f"{seeds(ends[:, 2], lambda v: f'{v:.0f}')} ({ends[:, 2].mean():.0f})",
            f"{seeds(bests, lambda v: f'{v:.0f}')} ({bests.mean():.0f})",
            f"{seeds(ends[:, 2] / bests, lambda v: f'{v:.2f}')} ({ends[:, 2].mean() / bests.mean():.2f})",
            seeds(ends[:, 3], lambda v: f"{v:.2f}"),
            seeds(firsts, lambda v: "never" if math.isnan(v) else f"{v:.0f} s"),
            seeds(ends, lambda end: f"{short_e(end[1])} at {end[0]:.0f} s"),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot(env_name: str, runs: dict[str, list[np.ndarray]], budget_s: float, path: Path) -> Path:
    from susacer_jax.figures import figure, finish_axes, write_png

    fig = figure(8, 5)
    ax = fig.add_subplot()
    grid = np.linspace(0.0, budget_s, 200)
    for trainer, seed_rows in runs.items():
        if not seed_rows:
            continue
        curves = np.array([curve_on_grid(rows, grid) for rows in seed_rows])
        # Drawn from the moment every seed has evaluated once (before that: still compiling).
        mean = curves.mean(axis=0)
        # Solid while some seed is still training, dotted once every seed's run has ended (its last evaluation
        # holds): a run that ends early is not mistaken for one that stopped learning.
        ended = np.flatnonzero(grid > max(rows[-1, 0] for rows in seed_rows))
        solid = slice(0, ended[0] + 1 if len(ended) else len(grid))  # up to the first point that shows the end
        (line,) = ax.plot(grid[solid] / 60, mean[solid], label=f"{trainer} (n={len(seed_rows)})")
        ax.plot(grid[ended] / 60, mean[ended], color=line.get_color(), linestyle=":")
        if len(seed_rows) > 1:
            ax.fill_between(grid / 60, curves.min(axis=0), curves.max(axis=0), color=line.get_color(), alpha=0.2,
                            linewidth=0)
    ax.set_xlabel("wall-clock minutes (compilation and evaluation included)")
    ax.set_ylabel("evaluation return (mean action, 5 episodes)")
    finish_axes(ax, f"Brax {env_name}: mean over seeds, band = range of seeds, dotted = every run has ended")
    return write_png(fig, path)


def report(out: Path, env_names: list[str], trainers: list[str], seeds: list[int], budget_s: float) -> dict:
    """The figures of :func:`summarize` from the runs stored under ``out`` (seeds not yet run are left out), with
    ``wall_clock_<env>_<budget>s.png`` (the curves) and ``.md`` (:func:`table`) written for each env."""
    from susacer_jax.files import write_atomic

    runs: dict[tuple[str, str], list[np.ndarray]] = {}
    for env_name in env_names:
        for trainer in trainers:
            found = [run_path(out, env_name, trainer, seed, budget_s) for seed in seeds]
            runs[(env_name, trainer)] = [read_run(p) for p in found if p.is_file()]
    for env_name in env_names:
        env_runs = {t: rows for (e, t), rows in runs.items() if e == env_name}
        plot(env_name, env_runs, budget_s, out / f"wall_clock_{env_name}_{budget_s:g}s.png")
        write_atomic(out / f"wall_clock_{env_name}_{budget_s:g}s.md", table(env_name, env_runs, budget_s))
    return summarize(runs, budget_s)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--budget-s", type=float, default=900.0, help="wall-clock budget per run (default 900)")
    parser.add_argument("--envs", nargs="+", default=["ant", "hopper"])
    parser.add_argument("--trainers", nargs="+", default=list(TRAINERS), choices=TRAINERS)
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--host-devices", type=int, default=2)
    parser.add_argument("--ppo-steps", type=int, default=6_000_000, help="env steps of ppo and brax_ppo")
    parser.add_argument("--sac-steps", type=int, default=1_000_000, help="env steps of brax_sac")
    parser.add_argument("--out", default="benchmarks/results/wall_clock")
    parser.add_argument("--report-only", action="store_true",
                        help="run nothing: the PNGs and the JSON line from the runs stored under --out")
    args = parser.parse_args(argv)
    if args.budget_s <= 0:
        parser.error(f"--budget-s must be > 0, got {args.budget_s}")
    devices = use_host_devices(args.host_devices)
    import_brax()
    import envs

    envs.enable_compilation_cache()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for index, seed in enumerate([] if args.report_only else args.seeds):
        order = args.trainers[index % len(args.trainers):] + args.trainers[: index % len(args.trainers)]
        for env_name in args.envs:
            for trainer in order:
                path = run_path(out, env_name, trainer, seed, args.budget_s)
                if path.is_file():
                    continue  # finished in an earlier call
                log(f"{env_name} {trainer} seed {seed}: {args.budget_s:.0f} s")
                clock = Clock(args.budget_s)
                trainer_runner(trainer, args)(env_name, seed, clock)
                write_run(path, clock.rows)
    figures = report(out, args.envs, args.trainers, args.seeds, args.budget_s)
    print(json.dumps({"benchmark": "wall_clock", **provenance(), "budget_s": args.budget_s, "host_devices": devices,
                      "seeds": args.seeds, "ppo_steps": args.ppo_steps, "sac_steps": args.sac_steps, **figures}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
