"""The training loop of one run: ``train(cfg, run_dir)``.

It compiles one training chunk (``eval.interval`` environment steps as one ``lax.scan``) and one evaluator ahead
of time, then alternates them, writing the run folder (``susacer_jax.run.folder``) and checkpoints as it goes.
"""

import dataclasses
import math
import os
import shutil
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
from omegaconf import DictConfig

from susacer_jax.run import checkpoint
from susacer_jax.run.folder import RunFolder, resolved_config
from susacer_jax.run.logger import RunLogger, format_duration, sweep_line
from susacer_jax.run.plan import RunPlan, plan_run
from susacer_jax.run.programs import Program, single_program
from susacer_jax.run.provenance import code_version, cpu_description, provenance, resumed_code


class TrainingDiverged(RuntimeError):
    """A loss or a parameter became NaN or infinite; the message names the step and the quantity."""


def train(cfg: DictConfig, run_dir: str | os.PathLike, log=print,
          progress_fn: Callable[[int, dict], None] | None = None) -> dict[str, Any]:
    """Run one training run described by ``cfg`` and write its run folder; returns the summary.

    ``progress_fn(step, row)``, when given, is called after every evaluation (as Brax's trainers call theirs): at
    step 0 with the evaluation's row of evaluations.csv, after every chunk with that row and the chunk's row of
    metrics.csv (``train_s``, the losses, ...). It runs outside the timed part of the loop, so the time it takes
    does not count in ``train_s`` or in the env steps/s.

    With ``cfg.resume`` set (see ``checkpoint.resume_config``), the run continues from the newest valid checkpoint
    in ``run_dir`` (or starts from scratch when there is none) and writes the same evaluations as a run that was
    never interrupted; a budget at or below the steps the run has trained changes nothing on disk and returns
    ``{"nothing_to_train": True, "env_steps": trained}``. With ``checkpoint.stop_after`` set, the run stops at the
    first checkpoint written after that much wall time and returns ``{"stopped_at": step, "env_steps": budget}``
    instead (no summary.json yet).
    """
    start = time.perf_counter()
    plan = plan_run(cfg)  # every config check, before building anything
    if plan.resume:
        trained = checkpoint.trained_steps(run_dir)
        if plan.env_steps <= trained:  # a smaller budget must not rewrite the run's records
            log(nothing_to_train(run_dir, trained, plan.env_steps))
            return {"nothing_to_train": True, "env_steps": trained}
    program = single_program(cfg, plan)
    (summary,) = run_program(program, [cfg], [run_dir], log, progress_fn=progress_fn, start=start)
    return summary


def nothing_to_train(run_dir: str | os.PathLike, trained: int, budget: int) -> str:
    """What a resume says when the run has already trained ``budget`` env steps or more."""
    return (f"nothing to train: {run_dir} has {trained} env steps and total_timesteps would end it at {budget}; "
            "the run folder is left as it is (give a larger total_timesteps to extend it)")


@dataclasses.dataclass
class LoopState:
    """What the loop knows between chunks, besides the train state: the run folders and their loggers, the
    points still training, the clock a checkpoint saves (``clock``: chunk, train_s, eval_s, wall_s) and the code
    and CPU that make the numbers."""

    program: Program
    state: Any  # the program's train state
    folders: list[RunFolder]
    run_logs: list[RunLogger]
    clock: dict  # chunk (the last one done), train_s, eval_s, wall_s: saved with every checkpoint
    code: str
    cpu: str
    start: float  # perf_counter at the start of this process's part of the run
    wall_before: float  # wall time of the processes before this one (a resumed run)
    train_before: float  # train_s of the processes before this one
    first_chunk: int  # the first chunk this process trains
    resumed: bool
    last_saved: int | None  # the chunk of the newest checkpoint
    live: set[int]  # points still training (a diverged one drops out)

    @property
    def plan(self) -> RunPlan:
        return self.program.plan

    @property
    def single(self) -> bool:
        return len(self.folders) == 1

    @property
    def start_step(self) -> int:
        return (self.first_chunk - 1) * self.plan.steps_per_chunk


def run_program(program: Program, cfgs: Sequence[DictConfig], run_dirs: Sequence[str | os.PathLike], log=print,
                progress_fn: Callable[[int, dict], None] | None = None, on_diverged: Callable | None = None,
                start: float | None = None) -> list[dict | None]:
    """The one training loop: evaluate, then chunk by chunk train, check, evaluate, checkpoint and log, writing
    each point's run folder (``cfgs[i]`` into ``run_dirs[i]``); returns each point's summary (None for a point that
    diverged), or each point's ``{"stopped_at": step, ...}`` when ``checkpoint.stop_after`` stopped the program.

    A point whose losses or parameters stop being finite raises TrainingDiverged when the program has one point;
    with several, ``on_diverged(i, error)`` is told and the others go on. The evaluations, metrics, checkpoints,
    TensorBoard events and summary of a point are those of a single run (a sweep point's folder can be resumed,
    evaluated and rendered as one). The settings come from ``program.plan``; ``cfgs`` are what each run folder
    records (config.yaml).
    """
    loop = open_loop(program, cfgs, run_dirs, log, time.perf_counter() if start is None else start)
    plan = program.plan
    try:
        if not loop.resumed:
            first = evaluate_points(loop, 0, 0)
            for i, row in first.items():
                loop.run_logs[i].evaluation(0, row)
            if progress_fn is not None:
                progress_fn(0, first[0])
        for chunk in range(loop.first_chunk, plan.num_chunks + 1):
            metrics_rows = train_chunk(loop, chunk, on_diverged)
            if not loop.live:
                break
            step = chunk * plan.steps_per_chunk
            evaluations = evaluate_points(loop, chunk, step)
            if program.begin_episodes is not None:
                loop.state = program.begin_episodes(loop.state, chunk)
            if checkpoint_due(loop, chunk):
                save_checkpoints(loop, chunk)
                if stop_due(loop, chunk):
                    return stop(loop, step, log)
            log_progress(loop, step, evaluations, metrics_rows, log, progress_fn)
        if loop.first_chunk > plan.num_chunks:
            log(f"nothing to train: the run already has {loop.start_step} env steps (pass total_timesteps=N with a "
                "larger N to extend it)")
        if plan.checkpoint.enabled and loop.last_saved != plan.num_chunks and loop.live:
            save_checkpoints(loop, plan.num_chunks)
    except BaseException:
        for run_log in loop.run_logs:  # quietly: a full disk already raised, and its error names the file
            run_log.close(quiet=True)
        raise
    return finish(loop, log)


def open_loop(program: Program, cfgs: Sequence[DictConfig], run_dirs: Sequence[str | os.PathLike], log,
              start: float) -> LoopState:
    """The run folders opened (and, on a resume, set back to the newest checkpoint, with its train state), the
    log's first line written, and the loggers started."""
    plan = program.plan
    folders = [RunFolder(d, resolved_config(c, program.train_env.backend), program.train_env.dt)
               for c, d in zip(cfgs, run_dirs, strict=True)]
    restored = _restored(plan, folders, log)
    state = program.state
    # The code and CPU that make this run's numbers, read now: a commit while it trains must not be what its summary
    # names.
    code, cpu = code_version(), cpu_description()
    clock = {"chunk": 0, "train_s": 0.0, "eval_s": 0.0, "wall_s": 0.0}
    if restored is not None:
        # After compiling: restored arrays are committed to their device, which would lower to another program
        # (a compile-cache miss); the compiled one takes them as they are.
        fresh = program.split(state)
        state = program.join([resume_state(r, f, folder) for r, f, folder in zip(restored, fresh, folders,
                                                                                 strict=True)])
        clock = {k: restored[0].loop[k] for k in clock}
        code = resumed_code(restored[0].loop.get("code"), code)
        cpu = resumed_code(restored[0].loop.get("cpu"), cpu)
        if program.begin_episodes is not None:  # the same fresh episodes as the uninterrupted run began here
            state = program.begin_episodes(state, clock["chunk"])
        for r, folder in zip(restored, folders, strict=True):
            log(f"resuming {folder.path} from {r.path.name} (step {r.step}, evaluation {clock['chunk']})")
    single = len(folders) == 1
    log(program.start_line + (f" | run dir {folders[0].path}" if single else ""))
    first_chunk = clock["chunk"] + 1
    for folder in folders:
        if first_chunk <= plan.num_chunks:  # a run extended past its old budget has no summary until it ends again
            (folder.path / "summary.json").unlink(missing_ok=True)
    start_step = (first_chunk - 1) * plan.steps_per_chunk
    # One console per program: a single run's progress, or (for several points) a line per chunk from the loop.
    run_logs = [RunLogger(plan.logger, f.path, plan.env_steps, start_step=start_step, log=log if single else _quiet)
                for f in folders]
    return LoopState(program=program, state=state, folders=folders, run_logs=run_logs, clock=clock, code=code,
                     cpu=cpu, start=start, wall_before=clock["wall_s"], train_before=clock["train_s"],
                     first_chunk=first_chunk, resumed=restored is not None,
                     last_saved=clock["chunk"] if restored is not None else None, live=set(range(len(folders))))


def evaluate_points(loop: LoopState, index: int, step: int) -> dict[int, dict]:
    """Evaluation ``index`` (0: before training) at env step ``step``: each live point's row of evaluations.csv."""
    eval_start = time.perf_counter()
    result = loop.program.evaluate(loop.state, index)
    loop.clock["eval_s"] += time.perf_counter() - eval_start
    return {i: loop.folders[i].add_evaluation(step, result.returns[i], result.lengths[i],
                                              {k: v[i] for k, v in result.info.items()}) for i in sorted(loop.live)}


def train_chunk(loop: LoopState, chunk: int, on_diverged: Callable | None) -> dict[int, dict]:
    """Train chunk ``chunk`` and check each live point's metrics: its rows of metrics.csv. A point that diverged
    raises TrainingDiverged (one point) or drops out, told to ``on_diverged(i, error)``."""
    chunk_start = time.perf_counter()
    loop.state, metrics = loop.program.chunk(loop.state)
    loop.clock["train_s"] += time.perf_counter() - chunk_start
    step = chunk * loop.plan.steps_per_chunk
    rows = {}
    for i in sorted(loop.live):
        point_metrics = {k: float(v[i]) for k, v in metrics.items()}
        try:
            check_finite(point_metrics, step, loop.folders[i].path)
        except TrainingDiverged as error:
            if loop.single:
                raise
            loop.live.discard(i)
            on_diverged(i, error)
            continue
        rows[i] = loop.folders[i].add_metrics(step, point_metrics, wall_s=loop.wall_before + time.perf_counter()
                                              - loop.start, train_s=loop.clock["train_s"])
    return rows


def checkpoint_due(loop: LoopState, chunk: int) -> bool:
    """Whether a checkpoint is written after ``chunk``: every ``checkpoint.every`` chunks, and after the last."""
    settings = loop.plan.checkpoint
    return settings.enabled and (chunk % settings.every == 0 or chunk == loop.plan.num_chunks)


def save_checkpoints(loop: LoopState, chunk: int) -> None:
    """Each live point's checkpoint after ``chunk``, with the clock, provenance and the rows written so far."""
    loop.clock.update(chunk=chunk, wall_s=loop.wall_before + time.perf_counter() - loop.start)
    for i, point_state in enumerate(loop.program.split(loop.state)):
        if i in loop.live:
            folder = loop.folders[i]
            checkpoint.save(folder.path, chunk * loop.plan.steps_per_chunk, point_state,
                            {**loop.clock, "code": loop.code, "cpu": loop.cpu, "evaluations": folder.evaluations,
                             "metrics": folder.metrics},
                            loop.plan.checkpoint)
    loop.last_saved = chunk


def stop_due(loop: LoopState, chunk: int) -> bool:
    """Whether ``checkpoint.stop_after`` ends this process at the checkpoint just written (never at the last)."""
    stop_after = loop.plan.checkpoint.stop_after
    return (stop_after is not None and chunk < loop.plan.num_chunks
            and time.perf_counter() - loop.start >= stop_after)


def stop(loop: LoopState, step: int, log) -> list[dict]:
    """Close the loggers and say how the run continues; each point's ``{"stopped_at": step, "env_steps": ...}``."""
    for run_log in loop.run_logs:
        run_log.close()
    where = f"resume={loop.folders[0].path}" if loop.single else "resume=RUN_DIR, for each point,"
    log(f"stopped at step {step} of {loop.plan.env_steps} (checkpoint.stop_after="
        f"{loop.plan.checkpoint.stop_after:g} s); {where} continues the run")
    return [{"stopped_at": step, "env_steps": loop.plan.env_steps} for _ in loop.folders]


def log_progress(loop: LoopState, step: int, evaluations: dict[int, dict], metrics_rows: dict[int, dict], log,
                 progress_fn: Callable | None) -> None:
    """The chunk's console lines and TensorBoard scalars (rate and ETA over this process's part of the run), and
    ``progress_fn``."""
    plan = loop.plan
    done_here = step - loop.start_step
    train_here = loop.clock["train_s"] - loop.train_before
    eta = (plan.env_steps - step) * (time.perf_counter() - loop.start - loop.program.compile_s) / done_here
    updates = int(jax.device_get(loop.state.updates))
    for i in sorted(loop.live):
        loop.run_logs[i].evaluation(step, evaluations[i], metrics_rows[i], steps_per_s=done_here / train_here,
                                    eta_s=eta, updates=updates)
    if not loop.single and plan.logger.progress:
        log(sweep_line(step, plan.env_steps, len(loop.live) * done_here / train_here, eta,
                       [evaluations[i] for i in sorted(loop.live)]))
    if progress_fn is not None:
        progress_fn(step, {**metrics_rows[0], **evaluations[0]})


def finish(loop: LoopState, log) -> list[dict | None]:
    """Close the loggers and write each live point's summary.json; the summaries (None for a diverged point)."""
    for run_log in loop.run_logs:
        run_log.close()
    plan = loop.plan
    train_s = loop.clock["train_s"]
    common = {
        "env_steps": plan.env_steps,
        "updates": int(jax.device_get(loop.state.updates)),
        "wall_s": loop.wall_before + time.perf_counter() - loop.start,
        "compile_s": loop.program.compile_s,
        "train_s": train_s,
        "eval_s": loop.clock["eval_s"],
        "env_steps_per_s": plan.env_steps / train_s if train_s else math.nan,
        **loop.program.summary,
        **provenance(loop.code, loop.cpu),
    }
    summaries = [folder.finish(**common) if i in loop.live else None for i, folder in enumerate(loop.folders)]
    if loop.single:
        summary = summaries[0]
        log(f"done | final return {summary['final_return']:.2f} | AULC {summary['aulc']:.2f} | "
            f"{summary['env_steps_per_s']:.0f} env steps/s | wall {format_duration(summary['wall_s'])}")
    return summaries


def _quiet(*_: Any) -> None:
    pass


def _restored(plan: RunPlan, folders: Sequence[RunFolder], log) -> list[checkpoint.Checkpoint] | None:
    """Each point's newest valid checkpoint when the points resume (``resume``), or None to start from the
    beginning. Several points resume only together, from checkpoints at one step."""
    if not plan.resume:
        return None
    restored = [checkpoint.latest_valid(f.path, log) for f in folders]
    if any(r is None for r in restored):
        log(f"resume: {folders[0].path if len(folders) == 1 else 'a point'} has no valid checkpoint; the run "
            "starts from the beginning")
        return None
    if len({r.step for r in restored}) > 1:
        raise checkpoint.CheckpointError("resume: the points' newest checkpoints are at different steps "
                                         f"({', '.join(str(r.step) for r in restored)}); resume each on its own")
    return restored


def resume_state(restored: checkpoint.Checkpoint, fresh: Any, folder: "RunFolder") -> Any:
    """The train state of ``restored`` (shaped like ``fresh``), with the run folder's rows set back to it."""
    state = checkpoint.restore_state(restored, fresh)
    for step, path in checkpoint.checkpoint_steps(folder.path):
        if step > restored.step:  # damaged (validation skipped them); the resumed run writes them again
            shutil.rmtree(path, ignore_errors=True)
    folder.restore(restored.loop["evaluations"], restored.loop["metrics"])
    return state


def check_finite(metrics: dict[str, float], step: int, run_dir: str | os.PathLike | None = None) -> None:
    """Raise TrainingDiverged naming the step and the quantity if a metric or a parameter is NaN or infinite."""
    problem = None
    if not metrics.pop("params_finite"):
        problem = "a network parameter is NaN or infinite"
    else:
        for name, value in metrics.items():
            if name not in ("finished_return_sum",) and not math.isfinite(value):
                problem = f"{name} = {value}"
                break
    if problem is None:
        return
    kept = ""
    if run_dir is not None:
        saved = checkpoint.checkpoint_steps(run_dir)
        kept = (f"; the last checkpoint, {saved[0][1].name}, is kept (resume={run_dir} continues from it)" if saved
                else "; no checkpoint was written before it")
    raise TrainingDiverged(f"training diverged at step {step}: {problem}{kept}")
