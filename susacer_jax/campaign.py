"""Campaigns: a declared grid of training runs, run to the end across as many sittings as it takes.

    python -m susacer_jax.campaign paper_reduced                  # run or continue configs/campaign/paper_reduced.yaml
    python -m susacer_jax.campaign paper_reduced --stop-after 2h  # advance it for two hours, then stop cleanly
    python -m susacer_jax.campaign paper_reduced --stop-after 2h --finish-runs  # ... but finish the running runs
    python -m susacer_jax.campaign paper_reduced --status         # each point: done / partial at step s / not started
    python -m susacer_jax.campaign paper_reduced --grid 1         # only the file's first grid (no later extension)

A campaign file lists grids in order of priority; each grid is experiments x algorithms x seeds at one budget
(env steps), with overrides for every run. Every (experiment, algorithm, seed) is one point with one run folder,
``ROOT/<env>-<algo>[-<tag>]/seed<k>/``, written by ``python -m susacer_jax.train``. A point named by several grids
is one run trained first to the earlier grid's budget, then extended (``resume`` with a larger
``total_timesteps``, which gives the same evaluations as one long run), so the first evaluations of a long run are
those of the short one.

Calling the campaign again continues it: a point whose run has reached its budget is skipped, one that was
interrupted (killed, crashed, stopped by ``stop_after``) resumes from its newest valid checkpoint, so at most one
evaluation interval of work is lost. With ``finish_runs`` (``--finish-runs``) the deadline only stops new runs from
starting: the running ones reach their target, so no run folder is left part-way (a committed run, half extended,
would no longer be the committed one). A partial run keeps only its newest checkpoint; a finished one keeps none
(``keep_checkpoints: true`` keeps it). Checkpoints stay out of git (.gitignore); every other file of a run is small
and is meant to be committed.

``checkpoint_root: DIR`` puts each point's checkpoints in ``DIR/<env>-<algo>[-<tag>]/seed<k>/`` (its runs get
``checkpoint.dir``), outside the work tree. A checkout laid anew between sittings then loses only the uncommitted
partial run folders, and each is rebuilt from its newest checkpoint (whose manifest holds its config.yaml and rows)
before its job resumes; checkpoints of a run begun without the setting are moved there.

The runs go through a plain pool of ``workers`` threads, each driving one ``train`` process pinned to its share of
the cores: a JAX process fixes its CPU devices and XLA's thread pool (sized from the process's CPU affinity) when it
starts, so every run is its own process, and the pool needs a deadline, a lock per point and per-slot pinning,
which a few lines give more plainly than an engine would. On a Slurm cluster ``--launcher slurm`` hands the same
runs to submitit (the engine behind the project's Hydra Slurm launcher), one Slurm job per run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import yaml

from susacer_jax import config
from susacer_jax.config import ConfigError
from susacer_jax.paths import config_dir, config_group
from susacer_jax.run import checkpoint
from susacer_jax.time_scale import env_steps_per_budget_step

CAMPAIGN_DIR = config_group("campaign")
RUNNING = "RUNNING"  # a run folder's marker while a campaign process trains it: the pid
LOG = "train.log"  # each run's console output, appended by every sitting
CAMPAIGN_KEYS = ("root", "workers", "stop_after", "finish_runs", "keep_checkpoints", "checkpoint_root", "overrides",
                 "grids")
GRID_KEYS = ("experiments", "algos", "seeds", "budget", "overrides", "tag")


@dataclasses.dataclass(frozen=True)
class Point:
    """One run of a campaign: a point of its grids, the budget it ends at and its run folder."""

    experiment: str
    algo: str
    seed: int
    budget: int  # env steps: the largest budget of the grids that name it
    overrides: tuple[str, ...]  # the campaign's and its grid's overrides
    run_dir: Path
    eval_interval: int
    # Env steps per budget step: env.time_scale=k with keep_in_seconds.budget counts a budget in control steps of
    # the env's own step, k env steps each (susacer_jax/time_scale.py).
    steps_per_budget: int = 1
    # Where its checkpoints live (the campaign's checkpoint_root); None: in its run folder.
    checkpoint_dir: Path | None = None

    @property
    def name(self) -> str:
        return f"{self.run_dir.parent.name}/{self.run_dir.name}"

    @property
    def env_steps(self) -> int:
        """The env steps its run ends at."""
        return self.budget * self.steps_per_budget


@dataclasses.dataclass(frozen=True)
class Job:
    """Train ``point`` to ``target`` env steps (a grid's budget; the point's last job reaches ``point.budget``)."""

    point: Point
    target: int


@dataclasses.dataclass(frozen=True)
class Campaign:
    name: str
    root: Path
    workers: int
    stop_after: float | None  # seconds
    finish_runs: bool  # at stop_after, start no run but let the running ones reach their target
    keep_checkpoints: bool
    points: tuple[Point, ...]
    jobs: tuple[Job, ...]  # in order of priority


# ---------------------------------------------------------------------------------------------------------------
# Reading and checking a campaign file: every error is one line naming the field, raised before any run starts.


def load(name_or_path: str, *, workers: int | None = None, stop_after: str | float | None = None,
         finish_runs: bool | None = None, root: str | os.PathLike | None = None,
         grids: Sequence[int] | None = None, compose: Callable[[list[str]], Any] | None = None) -> Campaign:
    """The campaign ``configs/campaign/NAME.yaml`` of the package (or a path to a yaml file), checked; keyword
    arguments override the file's ``workers``, ``stop_after``, ``finish_runs`` and ``root`` (a relative root is taken
    from the current folder). ``grids`` keeps only those of the file's grids, numbered from 1 in the file's order,
    as if the others were not there (a point's budget is then the largest of the kept grids', so a later grid's
    extension does not start). ``compose(overrides)`` composes one run's config (default: Hydra's compose API over
    the package's ``configs/``)."""
    path = Path(name_or_path)
    if not path.suffix:
        path = CAMPAIGN_DIR / f"{name_or_path}.yaml"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in CAMPAIGN_DIR.glob("*.yaml")))
        raise ConfigError(f"campaign {name_or_path!r} is not a file nor one of: {known}")
    spec = yaml.safe_load(path.read_text()) or {}
    if not isinstance(spec, dict):
        raise ConfigError(f"{path}: a campaign file is a mapping with keys {', '.join(CAMPAIGN_KEYS)}")
    unknown = sorted(set(spec) - set(CAMPAIGN_KEYS))
    if unknown:
        raise ConfigError(f"campaign.{unknown[0]} is not a campaign key; the keys are: {', '.join(CAMPAIGN_KEYS)}")
    workers = spec.get("workers") if workers is None else workers
    workers = default_workers() if workers is None else workers
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"campaign.workers={workers!r} must be an integer >= 1 (or null: one per core)")
    stop_after = spec.get("stop_after") if stop_after is None else stop_after
    stop_after = None if stop_after is None else checkpoint.duration_seconds(stop_after, "campaign.stop_after")
    switches = {"campaign": {**spec, **({} if finish_runs is None else {"finish_runs": finish_runs})}}
    finish_runs = config.flag(switches, "campaign.finish_runs", missing=False)
    keep = config.flag(switches, "campaign.keep_checkpoints", missing=False)
    checkpoints = spec.get("checkpoint_root")
    if checkpoints is not None and (not isinstance(checkpoints, str) or not checkpoints.strip()):
        raise ConfigError(f"campaign.checkpoint_root={checkpoints!r} must be a folder path (or null: each run's "
                          "checkpoints in its run folder)")
    root = Path(root if root is not None else spec.get("root") or f"results/{path.stem}")
    if not root.is_absolute():
        root = Path.cwd() / root
    common = _overrides(spec.get("overrides"), "campaign.overrides")
    file_grids = spec.get("grids")
    if not isinstance(file_grids, list) or not file_grids:
        raise ConfigError("campaign.grids must be a non-empty list of grids (experiments, algos, seeds, budget)")
    kept = range(1, len(file_grids) + 1) if grids is None else _kept_grids(grids, len(file_grids))
    compose = compose or compose_config
    points: dict[Path, Point] = {}
    planned: list[tuple[Path, int]] = []
    for g, grid in enumerate(file_grids):
        if g + 1 not in kept:
            continue
        for point in _grid_points(grid, f"campaign.grids[{g}]", common, root, compose):
            known = points.get(point.run_dir)
            if known is not None and (known.experiment, known.overrides) != (point.experiment, point.overrides):
                raise ConfigError(f"campaign.grids[{g}]: {point.name} is also a point of an earlier grid with other "
                                  "settings (give one of the grids a tag)")
            points[point.run_dir] = point if known is None else dataclasses.replace(
                known, budget=max(known.budget, point.budget))
            planned.append((point.run_dir, point.budget))
    jobs, seen = [], set()
    for run_dir, target in planned:
        if (run_dir, target) not in seen:
            seen.add((run_dir, target))
            jobs.append(Job(points[run_dir], target))
    if checkpoints is not None:  # each point's checkpoints in their own folder under it, named as its run folder
        folder = Path(checkpoints).expanduser().absolute()
        points = {d: dataclasses.replace(p, checkpoint_dir=folder / d.relative_to(root)) for d, p in points.items()}
    final = tuple(points.values())
    jobs = [Job(points[j.point.run_dir], j.target) for j in jobs]
    return Campaign(path.stem, root, workers, stop_after, finish_runs, keep, final, tuple(jobs))


def _kept_grids(numbers: Sequence[int], count: int) -> list[int]:
    """``numbers`` (grids counted from 1), checked against a file of ``count`` grids."""
    if (not numbers or len(set(numbers)) != len(numbers)
            or not all(isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= count for n in numbers)):
        raise ConfigError(f"campaign --grid {list(numbers)} must name each grid once, by its number in the file: "
                          f"1 to {count}")
    return list(numbers)


def _overrides(value: Any, field: str) -> tuple[str, ...]:
    if value is None:
        return ()
    if not isinstance(value, list) or not all(isinstance(o, str) and "=" in o for o in value):
        raise ConfigError(f"{field}={value!r} must be a list of key=value overrides")
    for override in value:
        if override.split("=", 1)[0] in ("experiment", "algo", "seed", "total_timesteps", "resume"):
            raise ConfigError(f"{field}: {override} is set by the grid (experiments, algos, seeds, budget)")
    return tuple(value)


def _grid_points(grid: Any, field: str, common: tuple[str, ...], root: Path, compose) -> list[Point]:
    from susacer_jax.run.plan import plan_run

    if not isinstance(grid, dict):
        raise ConfigError(f"{field} must be a mapping with keys {', '.join(GRID_KEYS)}")
    unknown = sorted(set(grid) - set(GRID_KEYS))
    if unknown:
        raise ConfigError(f"{field}.{unknown[0]} is not a grid key; the keys are: {', '.join(GRID_KEYS)}")
    lists = {}
    for key, kind in (("experiments", str), ("algos", str), ("seeds", int)):
        value = grid.get(key)
        if (not isinstance(value, list) or not value
                or not all(isinstance(v, kind) and not isinstance(v, bool) for v in value)):
            raise ConfigError(f"{field}.{key}={value!r} must be a non-empty list of "
                              f"{'integers' if kind is int else 'names'}")
        if len(set(value)) != len(value):
            raise ConfigError(f"{field}.{key}={value!r} names an entry twice")
        lists[key] = value
    budget = grid.get("budget")
    if isinstance(budget, float) and budget.is_integer():
        budget = int(budget)
    if isinstance(budget, bool) or not isinstance(budget, int) or budget < 1:
        raise ConfigError(f"{field}.budget={budget!r} must be a positive integer (env steps)")
    tag = grid.get("tag")
    if tag is not None and (not isinstance(tag, str) or not tag.replace("_", "").replace(".", "").isalnum()):
        raise ConfigError(f"{field}.tag={tag!r} must be a short name of letters, digits, '_' and '.'")
    overrides = common + _overrides(grid.get("overrides"), f"{field}.overrides")
    experiments = available("experiment")
    algos = available("algo")
    points = []
    for experiment in lists["experiments"]:
        if experiment not in experiments:
            raise ConfigError(f"{field}.experiments: {experiment!r} is not one of: {', '.join(experiments)}")
        folders = {}
        for algo in lists["algos"]:
            if algo not in algos:
                raise ConfigError(f"{field}.algos: {algo!r} is not one of: {', '.join(algos)}")
            cfg = compose([f"experiment={experiment}", f"algo={algo}", f"total_timesteps={budget}", *overrides])
            try:
                plan_run(cfg)
            except ConfigError as error:
                raise ConfigError(f"{field} ({experiment}, {algo}): {error}") from None
            interval = int(cfg.eval.interval)
            if budget < interval:
                raise ConfigError(f"{field}.budget={budget} is below one evaluation interval "
                                  f"(eval.interval={interval})")
            scale = env_steps_per_budget_step(cfg)
            folders[algo] = (f"{cfg.env.name}-{algo}" + (f"-{tag}" if tag else ""), interval, scale)
        # Seed by seed, the algorithms side by side: the first finished runs already compare them.
        for seed in lists["seeds"]:
            for algo, (folder, interval, scale) in folders.items():
                points.append(Point(experiment, algo, seed, budget, overrides, root / folder / f"seed{seed}",
                                    interval, scale))
    return points


def available(group: str) -> list[str]:
    """The names of ``susacer_jax/configs/<group>/*.yaml``."""
    return sorted(p.stem for p in config_group(group).glob("*.yaml"))


def compose_config(overrides: list[str]) -> Any:
    """One run's config, composed by Hydra from the package's ``configs/`` as ``python -m susacer_jax.train`` does."""
    from hydra import compose, initialize_config_dir
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    try:
        with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
            return compose("config", overrides=overrides)
    except (HydraException, OmegaConfBaseException) as error:
        raise ConfigError(f"campaign overrides {' '.join(overrides)}: {str(error).splitlines()[0]}") from None


def default_workers() -> int:
    """One run per core (benchmarks/campaign_throughput.py measures the layouts; docs/benchmarks.md)."""
    from envs.sharding import core_count

    return core_count()


# ---------------------------------------------------------------------------------------------------------------
# A point's state, read from its run folder.


@dataclasses.dataclass(frozen=True)
class PointState:
    step: int  # env steps a resumed run would start from (the end of the run, once it has finished)
    finished: bool  # summary.json is there: the run ended at ``step``
    running: bool  # a campaign process is training it now
    steps_per_s: float | None  # its env steps per wall second so far (wall_s of metrics.csv), if it trained a chunk
    checkpoint: int | None = None  # the step of its newest valid checkpoint, if it has one

    def resumes_from(self, target: int) -> int:
        """The env step that training towards ``target`` starts from: a run that ended below it continues from its
        checkpoint, and one whose checkpoint is gone (a fresh clone keeps none) trains again from step 0."""
        if self.finished and self.step < target:
            return self.checkpoint or 0
        return self.step


def point_state(point: Point) -> PointState:
    run_dir = point.run_dir
    summary = _read_json(run_dir / "summary.json")
    saved = [s for s, path in checkpoint.checkpoint_steps(run_dir, checkpoints_of(point))
             if (path / checkpoint.MANIFEST).is_file()]
    newest = saved[0] if saved else None
    if summary is not None and "env_steps" in summary:
        step, finished = int(summary["env_steps"]), True
    else:
        step, finished = (newest or 0), False
    return PointState(step, finished, _running(run_dir), _rate(run_dir), newest)


def checkpoints_of(point: Point) -> Path:
    """The folder that holds a point's checkpoints: the campaign's place for it, unless that is empty and its run
    folder records another one (a run started before the campaign named a checkpoint_root; ``gather_checkpoints``
    moves them)."""
    recorded = checkpoint.checkpoint_root(point.run_dir)
    if point.checkpoint_dir is None or (not checkpoint.checkpoint_steps(point.run_dir, point.checkpoint_dir)
                                        and checkpoint.checkpoint_steps(point.run_dir, recorded)):
        return recorded
    return point.checkpoint_dir


def gather_checkpoints(point: Point, log: Callable[[str], Any]) -> None:
    """Before a point's job: put its run folder back from its newest checkpoint if the folder is gone (a work tree
    laid anew between sittings, the checkpoints kept outside it), and move checkpoints that sit elsewhere into the
    campaign's place for them (the job's ``checkpoint.dir`` then records it)."""
    if point.checkpoint_dir is None:
        return
    checkpoint.restore_run_folder(point.run_dir, point.checkpoint_dir, log)
    source = checkpoints_of(point)
    if source != point.checkpoint_dir and (point.run_dir / "config.yaml").is_file():
        import shutil

        point.checkpoint_dir.mkdir(parents=True, exist_ok=True)
        for _, path in checkpoint.checkpoint_steps(point.run_dir, source):
            shutil.move(str(path), str(point.checkpoint_dir / path.name))
        checkpoint.record_dir(point.run_dir, point.checkpoint_dir)
        log(f"{point.name}: checkpoints moved from {source} to {point.checkpoint_dir}")


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _running(run_dir: Path) -> bool:
    try:
        pid = int((run_dir / RUNNING).read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a killed process that nobody has reaped yet is a zombie: not running
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def _rate(run_dir: Path) -> float | None:
    """Env steps per second of wall time over the run's metrics rows, every sitting's included, with each sitting's
    start-up left out. Evaluations and checkpoints count, as an ETA must. An interval's wall time beyond its
    training time (``wall_s`` and ``train_s`` both add up over sittings) is its evaluation and checkpoint, plus, in
    the first interval of each sitting, start-up and compilation: each interval's overhead is capped at the median
    overhead, which keeps the first and drops the second."""
    try:
        lines = (run_dir / "metrics.csv").read_text().splitlines()
    except OSError:
        return None
    if len(lines) < 2:
        return None
    header = lines[0].split(",")
    try:
        rows = [dict(zip(header, line.split(","), strict=False)) for line in lines[1:]]
        points = [(float(r["step"]), float(r["wall_s"]), float(r["train_s"])) for r in rows]
    except (KeyError, ValueError):
        return None
    intervals, before = [], (0.0, 0.0, 0.0)
    for point in points:
        intervals.append(tuple(now - then for now, then in zip(point, before, strict=True)))
        before = point
    overhead = sorted(max(wall - train, 0.0) for _, wall, train in intervals)
    typical = overhead[len(overhead) // 2]
    steps = sum(s for s, _, _ in intervals)
    seconds = sum(train + min(max(wall - train, 0.0), typical) for _, wall, train in intervals)
    return steps / seconds if seconds > 0 else None


def job_done(job: Job, state: PointState) -> bool:
    return state.finished and state.step >= job.target * job.point.steps_per_budget


# ---------------------------------------------------------------------------------------------------------------
# Running.


def train_command(job: Job, stop_after_s: float | None, resume: bool = False) -> list[str]:
    """The ``python -m susacer_jax.train`` command line of ``job``: a resumed/extended run where the point's folder
    holds one (or ``resume``: where an earlier job will have written it), else a fresh one."""
    point = job.point
    # Always given: a resumed run would otherwise keep the stop_after of the sitting that started it.
    stop = "null" if stop_after_s is None else f"{max(stop_after_s, 1.0):.0f}"
    keep = ["checkpoint.keep=1", "logger.progress=false", f"checkpoint.stop_after={stop}",
            *([f"checkpoint.dir={point.checkpoint_dir}"] if point.checkpoint_dir is not None else [])]
    if resume or (point.run_dir / "config.yaml").is_file():
        return [sys.executable, "-m", "susacer_jax.train", f"resume={point.run_dir}",
                f"total_timesteps={job.target}", *keep]
    return [sys.executable, "-m", "susacer_jax.train", f"experiment={point.experiment}", f"algo={point.algo}",
            f"seed={point.seed}", f"total_timesteps={job.target}", *point.overrides, *keep,
            f"hydra.run.dir={point.run_dir}"]


def slot_cores(workers: int) -> list[list[int]]:
    """The cores of each worker slot: this process's cores dealt out evenly (a slot gets at least one)."""
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else list(range(os.cpu_count() or 1))
    if workers >= len(cores):
        return [[cores[i % len(cores)]] for i in range(workers)]
    size = len(cores) // workers
    return [cores[i * size:(i + 1) * size] if i < workers - 1 else cores[i * size:] for i in range(workers)]


def run_job(job: Job, cores: Sequence[int], campaign: Campaign, deadline: float | None,
            log: Callable[[str], Any]) -> int:
    """Train one job in a process pinned to ``cores``; returns its exit code. Its output is appended to LOG."""
    point = job.point
    gather_checkpoints(point, log)
    point.run_dir.mkdir(parents=True, exist_ok=True)
    stop_s = None if deadline is None or campaign.finish_runs else deadline - time.time()
    command = train_command(job, stop_s)
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = str(len(cores))
    # taskset pins the process before Python starts (no code runs between fork and exec in this threaded process);
    # the run then makes one CPU device per pinned core and XLA sizes its thread pool to them.
    pinned = ["taskset", "-c", ",".join(str(c) for c in cores), *command]
    with open(point.run_dir / LOG, "a") as out:
        out.write(f"\n$ {' '.join(command[1:])}   # cores {sorted(cores)}, {time.strftime('%Y-%m-%d %H:%M:%S')}\n")
        out.flush()
        process = subprocess.Popen(pinned, env=env, stdout=out, stderr=subprocess.STDOUT,
                                   stdin=subprocess.DEVNULL)
        (point.run_dir / RUNNING).write_text(f"{process.pid}\n")
        try:
            code = process.wait()
        finally:
            if process.poll() is None:
                process.kill()
            (point.run_dir / RUNNING).unlink(missing_ok=True)
    after = point_state(point)
    if code == 0 and job_done(job, after) and after.step >= point.env_steps and not campaign.keep_checkpoints:
        import shutil

        shutil.rmtree(checkpoint.checkpoint_root(point.run_dir), ignore_errors=True)
    word = ("done" if job_done(job, after) else f"stopped at step {after.step}") if code == 0 else f"failed ({code})"
    log(f"{point.name}: {word} (target {job.target}; log {point.run_dir / LOG})")
    return code


def run(campaign: Campaign, log: Callable[[str], Any] = print) -> dict[str, int]:
    """Run every job not done yet, ``campaign.workers`` at a time, until all are done or ``stop_after`` passes.

    Returns counts: jobs done before, trained to their target now, stopped by the deadline, failed."""
    start = time.time()
    deadline = None if campaign.stop_after is None else start + campaign.stop_after
    for point in campaign.points:  # finished runs' kept checkpoints too, before a new work tree loses them
        if not _running(point.run_dir):
            gather_checkpoints(point, log)
    pending = [j for j in campaign.jobs if not job_done(j, point_state(j.point))]
    counts = {"done_before": len(campaign.jobs) - len(pending), "finished": 0, "stopped": 0, "failed": 0}
    busy: set[Path] = set()
    lock = threading.Condition()
    stopping = "" if deadline is None else (
        f", {'starting no run' if campaign.finish_runs else 'stopping'} after {campaign.stop_after:.0f} s")
    log(f"campaign {campaign.name}: {len(campaign.jobs)} jobs, {counts['done_before']} done, {len(pending)} to run, "
        f"{campaign.workers} at a time{stopping} | {campaign.root}")

    def next_job() -> Job | None:
        with lock:
            while True:
                if not pending or (deadline is not None and time.time() >= deadline):
                    return None
                for job in pending:
                    # A point's jobs run in order, one at a time: its later budget extends its earlier one.
                    earlier = [j for j in pending if j.point.run_dir == job.point.run_dir]
                    if job.point.run_dir not in busy and earlier[0] is job:
                        pending.remove(job)
                        busy.add(job.point.run_dir)
                        return job
                lock.wait(timeout=5.0)

    def worker(cores: list[int]) -> None:
        while (job := next_job()) is not None:
            try:
                code = run_job(job, cores, campaign, deadline, log)
            except Exception as error:  # one run's failure must not stop the others
                log(f"{job.point.name}: could not run ({type(error).__name__}: {error})")
                code = -1
            with lock:
                busy.discard(job.point.run_dir)
                done = job_done(job, point_state(job.point))
                counts["finished" if code == 0 and done else "stopped" if code == 0 else "failed"] += 1
                if code != 0:  # its later jobs need this one
                    pending[:] = [j for j in pending if j.point.run_dir != job.point.run_dir]
                lock.notify_all()

    threads = [threading.Thread(target=worker, args=(cores,), daemon=True) for cores in slot_cores(campaign.workers)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    log(f"campaign {campaign.name}: {counts['finished']} trained to their target, {counts['stopped']} stopped, "
        f"{counts['failed']} failed, {len(pending)} not started | {time.time() - start:.0f} s")
    return counts


# ---------------------------------------------------------------------------------------------------------------
# Status.


def status_rows(campaign: Campaign) -> list[dict]:
    """One row per point: its state, step reached, budget and training rate."""
    rows = []
    for point in campaign.points:
        state = point_state(point)
        start = state.resumes_from(point.env_steps)
        if state.running:
            word = f"running, at step {state.step}"
        elif state.finished and state.step >= point.env_steps:
            word = "done"
        elif state.finished and start == 0:
            word = f"ended at {state.step}, no checkpoint"  # an extension trains again from step 0
        elif state.step > 0:
            word = f"partial at step {state.step}"
        else:
            word = "not started"
        rows.append({"point": point.name, "setting": point.run_dir.parent.name, "state": word, "step": start,
                     "budget": point.env_steps, "steps_per_s": state.steps_per_s})
    return rows


def eta_rates(rows: Sequence[dict]) -> list[float | None]:
    """The env steps/s the ETA assumes for each row's remaining steps (rows of ``status_rows``): the mean rate of the
    finished runs of its setting (the same point at other seeds), measured over whole runs; else its own rate so
    far; else the mean of every measured rate. A run's own early rate misleads: its first chunks may fill the replay
    buffer without updating, several times faster than the rest of the run."""
    measured = [r["steps_per_s"] for r in rows if r["steps_per_s"]]
    fallback = sum(measured) / len(measured) if measured else None
    finished: dict[str, list[float]] = {}
    for r in rows:
        if r["state"] == "done" and r["steps_per_s"]:
            finished.setdefault(r["setting"], []).append(r["steps_per_s"])
    siblings = {setting: sum(rates) / len(rates) for setting, rates in finished.items()}
    return [siblings.get(r["setting"]) or r["steps_per_s"] or fallback for r in rows]


def status_text(campaign: Campaign) -> str:
    rows = status_rows(campaign)
    width = max(len(r["point"]) for r in rows)
    lines = [f"campaign {campaign.name} | {campaign.root} | {campaign.workers} worker(s)"]
    remaining_s = 0.0
    for r, step_rate in zip(rows, eta_rates(rows), strict=True):
        left = r["budget"] - r["step"] if r["state"] != "done" else 0
        remaining_s += left / step_rate if step_rate else math.nan
        rate_text = f"{r['steps_per_s']:.0f} env steps/s" if r["steps_per_s"] else ""
        lines.append(f"  {r['point']:<{width}}  {r['state']:<31} budget {r['budget']:>9}  {rate_text}")
    done = sum(r["state"] == "done" for r in rows)
    if math.isnan(remaining_s):
        eta = "unknown (no run has trained a chunk yet)"
    else:
        eta = f"{remaining_s / campaign.workers / 3600:.1f} h with {campaign.workers} worker(s) at the measured rates"
    lines.append(f"{done} of {len(rows)} points done; time left about {eta}")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------------------------
# Slurm.


def submit_slurm(campaign: Campaign, parameters: dict[str, Any], log: Callable[[str], Any] = print,
                 cluster: str | None = None) -> list[Any]:
    """Submit every job not done yet as one Slurm job (through submitit); a point's jobs are chained by
    dependency, so its extension starts after its shorter run ends. Returns the submitit jobs. ``cluster``:
    submitit's executor (None: Slurm where there is one; "debug" runs each job in this process, for tests)."""
    import submitit

    executor = submitit.AutoExecutor(folder=str(campaign.root / ".submitit" / "%j"), cluster=cluster)
    executor.update_parameters(**parameters)
    submitted, last = [], {}
    for job in campaign.jobs:
        state = point_state(job.point)
        if job_done(job, state):
            continue
        gather_checkpoints(job.point, log)
        job.point.run_dir.mkdir(parents=True, exist_ok=True)
        before = last.get(job.point.run_dir)
        if before is not None:
            executor.update_parameters(slurm_additional_parameters={"dependency": f"afterok:{before.job_id}"})
        command = train_command(job, None, resume=before is not None)
        handle = executor.submit(subprocess.run, command, cwd=str(Path.cwd()), check=True)
        executor.update_parameters(slurm_additional_parameters={})
        last[job.point.run_dir] = handle
        submitted.append(handle)
        log(f"{job.point.name}: submitted job {handle.job_id} (target {job.target})")
    return submitted


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m susacer_jax.campaign", description=__doc__.splitlines()[0])
    parser.add_argument("campaign", help="a name under susacer_jax/configs/campaign/ or a path to a campaign yaml file")
    parser.add_argument("--status", action="store_true", help="print each point's state and an ETA; run nothing")
    parser.add_argument("--workers", type=int, help="runs at once (default: the file's, else one per core)")
    parser.add_argument("--stop-after", help="stop cleanly at the first checkpoint after this duration (2h, 90m)")
    parser.add_argument("--finish-runs", action="store_true", default=None,
                        help="with --stop-after: start no run after it, but let the running ones reach their target "
                             "(no run folder is left part-way, e.g. a committed run half extended)")
    parser.add_argument("--root", help="results root (default: the file's root, else results/NAME)")
    parser.add_argument("--grid", type=int, action="append", metavar="N",
                        help="run only the file's grid N (from 1, in the file's order; repeat for more), as if the "
                             "others were not there")
    parser.add_argument("--launcher", choices=("local", "slurm"), default="local",
                        help="local: a pool of pinned processes; slurm: one Slurm job per run (submitit)")
    parser.add_argument("--slurm", action="append", default=[], metavar="KEY=VALUE",
                        help="a submitit parameter for --launcher slurm (slurm_partition=gpu, timeout_min=720, ...)")
    args = parser.parse_args(argv)
    try:
        campaign = load(args.campaign, workers=args.workers, stop_after=args.stop_after,
                        finish_runs=args.finish_runs, root=args.root, grids=args.grid)
        if args.status:
            print(status_text(campaign))
            return 0
        if args.launcher == "slurm":
            parameters = {}
            for item in args.slurm:
                key, _, value = item.partition("=")
                if not key or not _:
                    raise ConfigError(f"--slurm {item!r} must be KEY=VALUE")
                parameters[key] = yaml.safe_load(value)
            submit_slurm(campaign, parameters)
            return 0
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    counts = run(campaign)
    return 1 if counts["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
