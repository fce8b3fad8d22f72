"""The training loop of one run: ``train(cfg, run_dir)``.

It compiles one training chunk (``eval.interval`` environment steps as one ``lax.scan``) and one evaluator ahead
of time, then alternates them, writing the run folder (``susacer_jax.run.folder``) and checkpoints as it goes.
"""

import dataclasses
import functools
import math
import os
import shutil
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import numpy as np
from omegaconf import DictConfig

import envs
from susacer_jax.core.replay import buffer_note
from susacer_jax.run import checkpoint
from susacer_jax.run.evaluation import make_evaluator
from susacer_jax.run.folder import RunFolder, resolved_config
from susacer_jax.run.logger import RunLogger, format_duration, sweep_line
from susacer_jax.run.plan import RunPlan, build_agent, make_env, plan_run
from susacer_jax.run.provenance import code_version, cpu_description, provenance, resumed_code


class TrainingDiverged(RuntimeError):
    """A loss or a parameter became NaN or infinite; the message names the step and the quantity."""


@dataclasses.dataclass
class Program:
    """K runs of one plan compiled as one program: what the loop drives. A single run is the program of one point
    (``single_program``, unbatched); a sweep piece is a vmapped one (``susacer_jax.sweep``).

    ``chunk(state) -> (state, metrics)`` and ``evaluate(state, index) -> EvalResult`` are compiled; metrics are
    {name: [K]} and the evaluation's arrays [K, episodes]. ``split(state)`` gives each point's own train state (what its
    checkpoint holds) and ``join(states)`` the program's state from them (a resume). ``begin_episodes(state, chunk)``
    starts fresh episodes (host simulators; None where the state holds the whole simulator).
    """

    plan: RunPlan
    train_env: envs.VecEnv
    state: Any  # the initial train state
    chunk: Callable[[Any], tuple[Any, dict]]
    evaluate: Callable[[Any, int], Any]  # -> run.evaluation.EvalResult of numpy arrays [K, episodes]
    split: Callable[[Any], list[Any]]
    join: Callable[[list[Any]], Any]
    compile_s: float
    start_line: str  # what the log's first line says of the program
    summary: dict  # fields every point's summary.json gets from the program
    begin_episodes: Callable[[Any, int], Any] | None = None


def single_program(cfg: DictConfig, plan: RunPlan) -> Program:
    """The program of one run: its agent's init, chunk and evaluator, compiled ahead of time, unbatched."""
    # spread: with several CPU devices (the CLI makes one per core) the physics is split over them (envs/sharding.py).
    train_env = make_env(cfg, cfg.num_envs, spread=True)
    eval_env = make_env(cfg, cfg.eval.episodes, spread=True)
    agent = build_agent(plan, train_env)
    init_key, eval_key = run_keys(cfg.seed)

    def train_chunk(state):
        return agent.train_chunk(state, plan.cycles_per_chunk)

    def evaluate(params, key):
        return make_evaluator(eval_env, agent.mean_action)(params, key)

    state = jax.jit(agent.init)(init_key, plan.hyper)
    compile_start = time.perf_counter()
    shardings, place = {}, (lambda s: s)
    if train_env.devices > 1:
        # The physics is split over several devices: each chunk hands the state back laid out as it came in, so
        # one compiled chunk takes every chunk's output (and the metrics come back whole).
        layout = jax.tree.map(lambda x: x.sharding, state)
        shardings = {"in_shardings": (layout,), "out_shardings": (layout, train_env.layout.whole)}
        place = functools.partial(jax.device_put, device=layout)
    compiled_chunk = jax.jit(train_chunk, donate_argnums=0, **shardings).lower(state).compile()
    compiled_eval = jax.jit(evaluate).lower(state.actor_params, eval_key).compile()
    begin = None
    # A host simulator's state lives in its processes, outside the train state: its runs start fresh episodes at
    # every evaluation boundary, so that a resumed run continues exactly as the uninterrupted one does.
    if train_env.backend in envs.HOST_BACKENDS:
        compiled_begin = jax.jit(agent.begin_episodes, donate_argnums=0).lower(state, init_key).compile()
        begin = lambda state, chunk: compiled_begin(state, episodes_key(init_key, chunk))  # noqa: E731
    compile_s = time.perf_counter() - compile_start

    def chunk(state):
        state, metrics = compiled_chunk(state)
        return state, {k: np.asarray(v)[None] for k, v in jax.device_get(metrics).items()}

    def evaluate_at(state, index):
        result = jax.device_get(compiled_eval(state.actor_params, evaluation_key(eval_key, index)))
        return jax.tree.map(lambda x: np.asarray(x)[None], result)

    replay_ratio = plan.algo.updates_per_cycle / (plan.algo.vector_steps_per_cycle * train_env.num_envs)
    split_note = f" split over {train_env.devices} cpu devices" if train_env.devices > 1 else ""
    if train_env.time_scale > 1:
        split_note += f" | control step {1000 * train_env.dt:.4g} ms (env.time_scale={train_env.time_scale})"
    start_line = (
        f"susacer_jax | devices {jax.devices()} | env {train_env.name} ({train_env.backend}, obs "
        f"{train_env.obs_size}, act {train_env.action_size}) | algo {cfg.algo.name} | num_envs {train_env.num_envs}"
        f"{split_note} | {plan.env_steps} env steps | replay ratio {replay_ratio:g} updates/env step "
        f"({plan.algo.updates_per_cycle} per {plan.algo.vector_steps_per_cycle} vector steps) | "
        # A split run's replay buffer is split by environment as the physics is (algos/off_policy.split_by_env).
        + buffer_note(state, f" split over {train_env.devices} devices" if train_env.devices > 1 else "")
        + f"compile {compile_s:.1f} s"
    )
    return Program(plan=plan, train_env=train_env, state=state, chunk=chunk, evaluate=evaluate_at,
                   split=lambda state: [state], join=lambda states: place(states[0]), compile_s=compile_s,
                   start_line=start_line, summary={"devices": train_env.devices}, begin_episodes=begin)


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
    checkpoint.settings(cfg)
    if cfg.get("resume"):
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


def run_program(program: Program, cfgs: Sequence[DictConfig], run_dirs: Sequence[str | os.PathLike], log=print,
                progress_fn: Callable[[int, dict], None] | None = None, on_diverged: Callable | None = None,
                start: float | None = None) -> list[dict | None]:
    """The one training loop: evaluate, then chunk by chunk train, check, evaluate, checkpoint and log, writing
    each point's run folder (``cfgs[i]`` into ``run_dirs[i]``); returns each point's summary (None for a point that
    diverged), or each point's ``{"stopped_at": step, ...}`` when ``checkpoint.stop_after`` stopped the program.

    A point whose losses or parameters stop being finite raises TrainingDiverged when the program has one point;
    with several, ``on_diverged(i, error)`` is told and the others go on. The evaluations, metrics, checkpoints,
    TensorBoard events and summary of a point are those of a single run (a sweep point's folder can be resumed,
    evaluated and rendered as one).
    """
    start = time.perf_counter() if start is None else start
    plan, state = program.plan, program.state
    cfg = cfgs[0]  # the settings all points share (everything but their swept numbers)
    ckpt_settings = checkpoint.settings(cfg)
    single = len(cfgs) == 1
    folders = [RunFolder(d, resolved_config(c, program.train_env.backend), program.train_env.dt)
               for c, d in zip(cfgs, run_dirs, strict=True)]
    restored = _restored(cfgs, folders, log)
    # The code and CPU that make this run's numbers, read now: a commit while it trains must not be what its summary
    # names.
    code, cpu = code_version(), cpu_description()
    loop = {"chunk": 0, "train_s": 0.0, "eval_s": 0.0, "wall_s": 0.0}
    if restored is not None:
        # After compiling: restored arrays are committed to their device, which would lower to another program
        # (a compile-cache miss); the compiled one takes them as they are.
        fresh = program.split(state)
        state = program.join([resume_state(r, f, folder) for r, f, folder in zip(restored, fresh, folders,
                                                                                 strict=True)])
        loop = {k: restored[0].loop[k] for k in loop}
        code = resumed_code(restored[0].loop.get("code"), code)
        cpu = resumed_code(restored[0].loop.get("cpu"), cpu)
        if program.begin_episodes is not None:  # the same fresh episodes as the uninterrupted run began here
            state = program.begin_episodes(state, loop["chunk"])
        for r, folder in zip(restored, folders, strict=True):
            log(f"resuming {folder.path} from {r.path.name} (step {r.step}, evaluation {loop['chunk']})")
    log(program.start_line + (f" | run dir {folders[0].path}" if single else ""))
    first_chunk = loop["chunk"] + 1
    for folder in folders:
        if first_chunk <= plan.num_chunks:  # a run extended past its old budget has no summary until it ends again
            (folder.path / "summary.json").unlink(missing_ok=True)
    start_step = (first_chunk - 1) * plan.steps_per_chunk
    # One console per program: a single run's progress, or (for several points) a line per chunk from the loop.
    run_logs = [RunLogger(c.logger, f.path, plan.env_steps, start_step=start_step, log=log if single else _quiet)
                for c, f in zip(cfgs, folders, strict=True)]
    wall_before = loop["wall_s"]  # wall time of the processes before this one (resumed runs)
    last_saved = loop["chunk"] if restored is not None else None
    live = set(range(len(cfgs)))

    def run_evaluation(index: int, step: int) -> dict[int, dict]:
        eval_start = time.perf_counter()
        result = program.evaluate(state, index)
        loop["eval_s"] += time.perf_counter() - eval_start
        return {i: folders[i].add_evaluation(step, result.returns[i], result.lengths[i],
                                             {k: v[i] for k, v in result.info.items()}) for i in sorted(live)}

    def save_checkpoint(chunk: int) -> None:
        nonlocal last_saved
        loop.update(chunk=chunk, wall_s=wall_before + time.perf_counter() - start)
        for i, point_state in enumerate(program.split(state)):
            if i in live:
                checkpoint.save(folders[i].path, chunk * plan.steps_per_chunk, point_state,
                                {**loop, "code": code, "cpu": cpu, "evaluations": folders[i].evaluations,
                                 "metrics": folders[i].metrics},
                                ckpt_settings)
        last_saved = chunk

    try:
        if restored is None:
            first = run_evaluation(0, 0)
            for i, row in first.items():
                run_logs[i].evaluation(0, row)
            if progress_fn is not None:
                progress_fn(0, first[0])
        for chunk in range(first_chunk, plan.num_chunks + 1):
            chunk_start = time.perf_counter()
            state, metrics = program.chunk(state)
            loop["train_s"] += time.perf_counter() - chunk_start
            step = chunk * plan.steps_per_chunk
            metrics_rows = {}
            for i in sorted(live):
                point_metrics = {k: float(v[i]) for k, v in metrics.items()}
                try:
                    check_finite(point_metrics, step, folders[i].path)
                except TrainingDiverged as error:
                    if single:
                        raise
                    live.discard(i)
                    on_diverged(i, error)
                    continue
                metrics_rows[i] = folders[i].add_metrics(step, point_metrics, wall_s=wall_before + time.perf_counter()
                                                         - start, train_s=loop["train_s"])
            if not live:
                break
            evaluations = run_evaluation(chunk, step)
            if program.begin_episodes is not None:
                state = program.begin_episodes(state, chunk)
            if ckpt_settings.enabled and (chunk % ckpt_settings.every == 0 or chunk == plan.num_chunks):
                save_checkpoint(chunk)
                if (ckpt_settings.stop_after is not None and chunk < plan.num_chunks
                        and time.perf_counter() - start >= ckpt_settings.stop_after):
                    for run_log in run_logs:
                        run_log.close()
                    where = f"resume={folders[0].path}" if single else "resume=RUN_DIR, for each point,"
                    log(f"stopped at step {step} of {plan.env_steps} (checkpoint.stop_after="
                        f"{cfg.checkpoint.stop_after}); {where} continues the run")
                    return [{"stopped_at": step, "env_steps": plan.env_steps} for _ in cfgs]
            done_here = step - start_step
            train_here = loop["train_s"] - (restored[0].loop["train_s"] if restored is not None else 0.0)
            eta = (plan.env_steps - step) * (time.perf_counter() - start - program.compile_s) / done_here
            updates = int(jax.device_get(state.updates))
            for i in sorted(live):
                run_logs[i].evaluation(step, evaluations[i], metrics_rows[i], steps_per_s=done_here / train_here,
                                       eta_s=eta, updates=updates)
            if not single and cfg.logger.progress:
                log(sweep_line(step, plan.env_steps, len(live) * done_here / train_here, eta,
                               [evaluations[i] for i in sorted(live)]))
            if progress_fn is not None:
                progress_fn(step, {**metrics_rows[0], **evaluations[0]})
        if first_chunk > plan.num_chunks:
            log(f"nothing to train: the run already has {start_step} env steps (pass total_timesteps=N with a "
                "larger N to extend it)")
        if ckpt_settings.enabled and last_saved != plan.num_chunks and live:
            save_checkpoint(plan.num_chunks)
    except BaseException:
        for run_log in run_logs:  # quietly: a full disk already raised, and its error names the file
            run_log.close(quiet=True)
        raise
    for run_log in run_logs:
        run_log.close()

    common = {
        "env_steps": plan.env_steps,
        "updates": int(jax.device_get(state.updates)),
        "wall_s": wall_before + time.perf_counter() - start,
        "compile_s": program.compile_s,
        "train_s": loop["train_s"],
        "eval_s": loop["eval_s"],
        "env_steps_per_s": plan.env_steps / loop["train_s"] if loop["train_s"] else math.nan,
        **program.summary,
        **provenance(code, cpu),
    }
    summaries = [folders[i].finish(**common) if i in live else None for i in range(len(cfgs))]
    if single:
        summary = summaries[0]
        log(f"done | final return {summary['final_return']:.2f} | AULC {summary['aulc']:.2f} | "
            f"{summary['env_steps_per_s']:.0f} env steps/s | wall {format_duration(summary['wall_s'])}")
    return summaries


def _quiet(*_: Any) -> None:
    pass


def _restored(cfgs: Sequence[DictConfig], folders: Sequence[RunFolder], log) -> list[checkpoint.Checkpoint] | None:
    """Each point's newest valid checkpoint when the points resume (``resume``), or None to start from the
    beginning. Several points resume only together, from checkpoints at one step."""
    if not cfgs[0].get("resume"):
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


def evaluation_key(eval_key: jax.Array, index: int) -> jax.Array:
    """The key of evaluation ``index`` (0 = before training) of a run whose evaluation key is ``eval_key``."""
    return jax.random.fold_in(eval_key, index)


def run_keys(seed: int) -> tuple[jax.Array, jax.Array]:
    """(init key, evaluation key) of a run with ``seed``."""
    init_key, eval_key = jax.random.split(jax.random.PRNGKey(seed))
    return init_key, eval_key


def episodes_key(init_key: jax.Array, chunk: int) -> jax.Array:
    """The key of the fresh episodes a host-simulator run begins after chunk ``chunk`` (agent.begin_episodes)."""
    return jax.random.fold_in(init_key, chunk)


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
