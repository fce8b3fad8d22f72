"""Sweeps: a grid of runs as one compiled program.

    python -m susacer_jax.train -m env=hopper algo.e0=2,4,8 algo.te=3e4,1e5,3e5 seed=0,1,2 hydra/launcher=vectorized

The numbers a sweep varies (:func:`susacer_jax.algos.swept_keys`: the seed and the fields of the algorithm's
``Hyper``) are arrays in the train state, so ``jax.vmap`` over a leading sweep axis of the train state runs many
points as one program. Points whose other settings (algorithm, shapes, env, budget, ...: everything else in the
config) are equal form one *program*; points that differ there run as separate programs, one after another, and
the log says which keys split them.

A program's points run in *pieces* of at most ``max_parallel`` points (``sweep.max_parallel``: every point holds its
own replay buffer, so this bounds memory; None = all at once, or as many as keep one piece's train states within
half of the device memory, host memory on CPU). Every piece of a program has the same size, so the program compiles
once: a short last piece is padded with copies of its last point, whose results are dropped. The sweep axis is
sharded over the JAX devices (a 1-D ``Mesh`` named ``sweep``; ``jit`` follows the sharding of the batched state),
with pieces padded to a multiple of the device count.

Every point writes a run folder of the same format as a single run, through the same loop
(``susacer_jax.run.loop.run_program``: checkpoints, TensorBoard, resume), and the
sweep writes ``sweep_summary.json`` and ``sweep_summary.csv`` (one row per point) into the sweep's folder.
A point that diverges (NaN) stops writing its folder (no summary.json, as a single run) and is marked in the sweep
summary; the other points of its piece go on.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from omegaconf import DictConfig, OmegaConf

import envs
from susacer_jax.algos import swept_keys
from susacer_jax.config import ConfigError
from susacer_jax.core.replay import buffer_note
from susacer_jax.files import csv_text, write_atomic
from susacer_jax.run.logger import format_duration
from susacer_jax.run.loop import run_program, train
from susacer_jax.run.plan import RunPlan, make_env, plan_run
from susacer_jax.run.programs import MEMORY_FRACTION, Program, VmappedProgram, devices_of, run_keys, stack_trees

# Config nodes that configure the sweep itself, not a run: ignored when grouping points into programs.
SWEEP_NODES = ("sweep", "hydra")

SUMMARY_NAME = "sweep_summary"
# sweep_summary columns: these, then the swept keys of the sweep's algorithms (seed, algo.<Hyper field>), then the
# outcome columns.
SUMMARY_HEAD = ("point", "program", "algo", "overrides")
SUMMARY_TAIL = (
    "status",
    "final_return",
    "aulc",
    "env_steps",
    "updates",
    "wall_s",
    "run_dir",
    "error",
)

@dataclasses.dataclass(frozen=True)
class PointGroup:
    """Sweep points that share one compiled program (they differ only in swept numbers): ``points`` index the
    sweep's configs, each planned once (``plans``). Not ``run.programs.Program``, the compiled program itself."""

    @property
    def plan(self) -> RunPlan:
        """The first point's plan: what the points share."""
        return self.plans[0]

    index: int
    points: tuple[int, ...]
    plans: tuple[RunPlan, ...]  # each point's plan (their static parts are equal)
    config: DictConfig  # the first point's config: its env (make_env), eval.episodes and all the points share


def _flatten(node: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(node, dict):
        flat: dict[str, Any] = {}
        for key, value in node.items():
            flat.update(_flatten(value, f"{prefix}{key}."))
        return flat
    return {prefix[:-1]: node}


def flat_config(cfg: DictConfig) -> dict[str, Any]:
    """The config resolved and flattened to ``{"algo.e0": 4.0, ...}``, without the sweep's own nodes."""
    container = OmegaConf.to_container(cfg, resolve=True)
    for node in SWEEP_NODES:
        container.pop(node, None)
    return _flatten(container)


def point_swept_keys(flat: dict[str, Any]) -> tuple[str, ...]:
    """The keys that may vary inside this point's program: the seed and its algorithm's Hyper fields."""
    return swept_keys(flat["algo.name"])


def static_key(flat: dict[str, Any]) -> str:
    """What fixes a point's compiled program: every config value except its algorithm's swept keys."""
    swept = point_swept_keys(flat)
    return json.dumps({k: v for k, v in flat.items() if k not in swept}, sort_keys=True, default=str)


def _ordered_union(groups) -> tuple[str, ...]:
    return tuple(dict.fromkeys(k for group in groups for k in group))


def _format_value(value: Any) -> str:
    return json.dumps(value) if isinstance(value, list | dict) else str(value)


def derived_overrides(flats: Sequence[dict[str, Any]]) -> list[list[str]]:
    """Per point, ``key=value`` for every key whose value is not the same at all points."""
    keys = sorted({k for flat in flats for k in flat})
    varying = [k for k in keys if len({_format_value(flat.get(k)) for flat in flats}) > 1]
    return [[f"{k}={_format_value(flat.get(k))}" for k in varying] for flat in flats]


def check_max_parallel(max_parallel: Any) -> int | None:
    if max_parallel is None:
        return None
    if isinstance(max_parallel, bool) or not isinstance(max_parallel, int) or max_parallel < 1:
        raise ConfigError(f"sweep.max_parallel={max_parallel!r} must be an integer >= 1 or null")
    return max_parallel


def plan_sweep(cfgs: Sequence[DictConfig], overrides: Sequence[Sequence[str]] | None = None) -> list[PointGroup]:
    """Check every point's config (plan_run, and the env's name/backend) and group the points into programs.

    Raises ConfigError (one line: the field first, then which point) before anything is compiled.
    """
    if not cfgs:
        raise ConfigError("a sweep needs at least one config")

    def where(index: int) -> str:
        return f"sweep point {index}" + (f" ({' '.join(overrides[index])})" if overrides else "")

    plans = []
    for index, cfg in enumerate(cfgs):
        try:
            plans.append(plan_run(cfg))
        except ConfigError as error:
            raise ConfigError(f"{error} [{where(index)}]") from None
    for index, cfg in enumerate(cfgs):
        try:  # env.name / env.backend / sizes; builds (does not compile) the env, cached for the run
            make_env(cfg, cfg.num_envs)
        except ValueError as error:  # one line naming env.<field>
            raise ConfigError(f"{error} [{where(index)}]") from None
    flats = [flat_config(cfg) for cfg in cfgs]
    by_key: dict[str, list[int]] = {}
    for index, flat in enumerate(flats):
        by_key.setdefault(static_key(flat), []).append(index)
    programs = []
    for number, points in enumerate(by_key.values()):
        first = cfgs[points[0]]
        programs.append(
            PointGroup(
                index=number,
                points=tuple(points),
                plans=tuple(plans[p] for p in points),
                config=first,
            )
        )
    return programs


def static_differences(cfgs: Sequence[DictConfig], programs: Sequence[PointGroup]) -> list[str]:
    """The non-swept config keys whose values differ between programs (why they are separate)."""
    flats = [flat_config(cfgs[p.points[0]]) for p in programs]
    swept = set(_ordered_union(point_swept_keys(flat) for flat in flats))
    keys = sorted({k for flat in flats for k in flat if k not in swept})
    return [k for k in keys if len({_format_value(flat.get(k)) for flat in flats}) > 1]


def run_sweep(
    cfgs: Sequence[DictConfig],
    run_dirs: Sequence[str | os.PathLike],
    max_parallel: int | None = None,
    log: Callable[[str], Any] = print,
    overrides: Sequence[Sequence[str]] | None = None,
    summary_dir: str | os.PathLike | None = None,
    resume: bool = False,
) -> list[dict[str, Any]]:
    """Run every config (one sweep point each) into its run folder; returns one summary dict per point.

    ``overrides``: per point, what distinguishes it (Hydra's job overrides; default: the config keys that vary).
    ``summary_dir``: where sweep_summary.{json,csv} go (default: the run folders' common parent).
    ``resume`` (``sweep.resume``): continue the sweep in the same folders instead of starting it again
    (:func:`piece_start`): a piece whose points have all reached the budget is skipped, one whose points all have
    checkpoints continues from them as one vmapped program, as the uninterrupted sweep would have run; a point that
    diverged in an earlier call (its row in sweep_summary.json) is left out and recorded as diverged again.
    A point's summary has ``status`` "completed", "stopped" (``checkpoint.stop_after``: resume its folder) or
    "diverged" (then ``error`` says where and why).
    """
    if len(cfgs) != len(run_dirs):
        raise ValueError(f"run_sweep: {len(cfgs)} configs but {len(run_dirs)} run folders")
    if overrides is not None and len(overrides) != len(cfgs):
        raise ValueError(f"run_sweep: {len(cfgs)} configs but {len(overrides)} override lists")
    max_parallel = check_max_parallel(max_parallel)
    programs = plan_sweep(cfgs, overrides)  # every check, before anything compiles
    start = time.perf_counter()
    flats = [flat_config(cfg) for cfg in cfgs]
    overrides = [list(o) for o in overrides] if overrides is not None else derived_overrides(flats)
    run_dirs = [Path(d) for d in run_dirs]
    summary_dir = Path(summary_dir) if summary_dir is not None else Path(os.path.commonpath(
        [d.resolve().parent for d in run_dirs]))
    rows: list[dict[str, Any] | None] = [None] * len(cfgs)
    summaries: list[dict[str, Any] | None] = [None] * len(cfgs)

    swept_columns = _ordered_union(point_swept_keys(flat) for flat in flats)
    if len(programs) > 1:
        log(f"sweep | {len(cfgs)} points as {len(programs)} separate programs, one after another: they differ in "
            f"{', '.join(static_differences(cfgs, programs))} (not vectorisable; only {', '.join(swept_columns)} "
            f"are)")
    else:
        log(f"sweep | {len(cfgs)} points as one vectorised program")

    def record(point: int, program: PointGroup, summary: dict[str, Any]) -> None:
        summaries[point] = summary
        rows[point] = {
            "point": point,
            "program": program.index,
            "algo": flats[point]["algo.name"],
            "overrides": " ".join(overrides[point]),
            **{k: flats[point].get(k) for k in swept_columns},
            "status": summary.get("status", "completed"),
            "final_return": summary.get("final_return"),
            "aulc": summary.get("aulc"),
            "env_steps": summary.get("env_steps"),
            "updates": summary.get("updates"),
            "wall_s": summary.get("wall_s"),
            "run_dir": str(run_dirs[point]),
            "error": summary.get("error"),
        }
        _write_summary(summary_dir, [r for r in rows if r is not None], time.perf_counter() - start)

    diverged = diverged_before(summary_dir, run_dirs) if resume else {}
    for program in programs:
        backend = make_env(program.config, program.config.num_envs).backend  # built (cached) by plan_sweep
        if backend not in envs.BRAX_BACKENDS:
            log(f"sweep program {program.index}: backend {backend} steps on the host and cannot be "
                f"vectorised; its {len(program.points)} points run one at a time")
            for point in program.points:
                if not _leave_out_diverged(program, [point], diverged, log, record):
                    continue
                start_as = piece_start([point], cfgs, run_dirs, program.plan.env_steps, backend) if resume else FRESH
                if start_as == DONE:
                    _record_done(program, [point], run_dirs, record)
                    continue
                cfg = _resumed(cfgs[point], run_dirs[point]) if start_as == RESUME else cfgs[point]
                summary = train(cfg, run_dirs[point], log=log)
                record(point, program, {"status": _status(summary), **summary})
            continue
        _run_program(program, cfgs, run_dirs, overrides, max_parallel, log, record, resume, diverged)

    total = time.perf_counter() - start
    done = [s for s in summaries if s is not None and s.get("status") == "completed"]
    log(f"sweep done | {len(done)}/{len(cfgs)} points completed in {len(programs)} program(s) | wall "
        f"{format_duration(total)} | summary {summary_dir / (SUMMARY_NAME + '.csv')}")
    return summaries  # type: ignore[return-value]


def _write_summary(folder: Path, rows: list[dict], wall_s: float) -> None:
    """Write sweep_summary.{csv,json}; rows of other run folders already there (an earlier batch of the same Hydra
    multirun) are kept, before this sweep's rows."""
    folder.mkdir(parents=True, exist_ok=True)
    rows = sorted(rows, key=lambda r: r["point"])
    ours = {r["run_dir"] for r in rows}
    try:
        earlier = json.loads((folder / f"{SUMMARY_NAME}.json").read_text())["points"]
    except (OSError, ValueError, KeyError, TypeError):
        earlier = []
    rows = [r for r in earlier if isinstance(r, dict) and r.get("run_dir") not in ours] + rows
    fixed = set(SUMMARY_HEAD + SUMMARY_TAIL)
    swept = _ordered_union([k for k in row if k not in fixed] for row in rows)
    write_atomic(folder / f"{SUMMARY_NAME}.csv", csv_text(SUMMARY_HEAD + swept + SUMMARY_TAIL, rows))
    write_atomic(folder / f"{SUMMARY_NAME}.json", json.dumps({"wall_s": wall_s, "points": rows}, indent=2) + "\n")


def _status(summary: dict) -> str:
    """A finished point's status: "stopped" by checkpoint.stop_after (its folder resumes) or "completed"."""
    return "stopped" if "stopped_at" in summary else "completed"


FRESH, RESUME, DONE = "fresh", "resume", "done"
# What a resumed sweep may give otherwise than the run it continues (as resume=RUN_DIR allows), and its own nodes.
RESUME_FREE = (*SWEEP_NODES, "resume", "total_timesteps", "logger", "checkpoint")


def piece_start(points: Sequence[int], cfgs, run_dirs, env_steps: int, backend: str) -> str:
    """How a resumed sweep starts a piece's ``points``: ``DONE`` when every point's run has reached ``env_steps``
    (its summary.json), ``RESUME`` when every point has a checkpoint (they continue together, so the newest ones
    must be at one step: ``run.loop`` checks), ``FRESH`` when none has either. A point whose run folder holds
    another config than this sweep gives it (other than ``RESUME_FREE``), or a piece whose points are not all at one
    of these, stops the sweep with one line."""
    from susacer_jax.run import checkpoint
    from susacer_jax.run.folder import resolved_config

    where = {}
    for point in points:
        run_dir = Path(run_dirs[point])
        if checkpoint.trained_steps(run_dir) >= env_steps and (run_dir / "summary.json").is_file():
            where[point] = DONE
        elif checkpoint.checkpoint_steps(run_dir):
            where[point] = RESUME
        else:
            where[point] = FRESH
            continue
        stored = _flatten(OmegaConf.to_container(OmegaConf.load(run_dir / "config.yaml")))
        given = _flatten(resolved_config(cfgs[point], backend))
        differ = sorted(k for k in set(stored) | set(given) if k.split(".")[0] not in RESUME_FREE
                        and stored.get(k) != given.get(k))
        if differ:
            raise ConfigError(f"sweep.resume: {run_dir} ran with {differ[0]}={stored.get(differ[0])!r}, this sweep "
                              f"gives {given.get(differ[0])!r} (start the sweep in another hydra.sweep.dir)")
    kinds = set(where.values())
    if len(kinds) > 1:
        states = ", ".join(f"{run_dirs[p]}: {where[p]}" for p in points)
        raise ConfigError(f"sweep.resume: the points of one piece must all be done, all have checkpoints or none "
                          f"({states}); resume each with resume=POINT_DIR")
    return kinds.pop()


def diverged_before(summary_dir: str | os.PathLike, run_dirs: Sequence[str | os.PathLike]) -> dict[int, dict]:
    """The points whose runs diverged in an earlier call of this sweep, as its sweep_summary.json recorded them:
    {point: its row}. A resumed sweep leaves them out (their newest checkpoints lie before the others', so they
    cannot continue with them); each can be resumed on its own with resume=POINT_DIR, after a change that keeps it
    finite. Empty where there is no summary yet."""
    try:
        rows = json.loads((Path(summary_dir) / f"{SUMMARY_NAME}.json").read_text())["points"]
    except (OSError, ValueError, KeyError, TypeError):
        return {}
    where = {Path(d).resolve(): point for point, d in enumerate(run_dirs)}
    found = {}
    for row in rows:
        if isinstance(row, dict) and row.get("status") == "diverged":
            point = where.get(Path(row.get("run_dir", "")).resolve())
            if point is not None:
                found[point] = row
    return found


def _leave_out_diverged(program, points, diverged: dict[int, dict], log, record) -> list[int]:
    """``points`` less those that diverged before (``diverged_before``), which are recorded as they were."""
    for point in (p for p in points if p in diverged):
        row = diverged[point]
        log(f"sweep point {point}: diverged before ({row.get('error')}); left out (sweep.resume)")
        record(point, program, {"status": "diverged", "error": row.get("error"), "wall_s": row.get("wall_s")})
    return [p for p in points if p not in diverged]


def _record_done(program, points, run_dirs, record) -> None:
    """Points a resumed sweep skips: their runs' summaries, as they finished."""
    for point in points:
        summary = json.loads((Path(run_dirs[point]) / "summary.json").read_text())
        record(point, program, {"status": "completed", **summary})


def _resumed(cfg: DictConfig, run_dir) -> DictConfig:
    """``cfg`` continuing the run in ``run_dir`` (the run's config, as ``piece_start`` checked)."""
    cfg = cfg.copy()
    OmegaConf.set_struct(cfg, False)
    cfg.resume = str(run_dir)
    return cfg


def _run_program(program, cfgs, run_dirs, overrides, max_parallel, log, record, resume: bool,
                 diverged: dict[int, dict]) -> None:
    """One program: its points in equal pieces, each piece one vmapped, device-sharded run. A resumed piece leaves
    out the points that diverged before (``diverged``); padding takes their places, so it compiles as before."""
    program_start = time.perf_counter()
    runner = VmappedProgram(program.plan, program.config, len(program.points), max_parallel)
    points = list(program.points)
    per_piece = math.ceil(len(points) / runner.num_pieces)
    for piece in range(runner.num_pieces):
        real = _leave_out_diverged(program, points[piece * per_piece : (piece + 1) * per_piece], diverged, log,
                                   record)
        if not real:
            continue
        start_as = piece_start(real, cfgs, run_dirs, runner.plan.env_steps, runner.train_env.backend) if resume \
            else FRESH
        if start_as == DONE:
            log(f"sweep program {program.index} piece {piece + 1}/{runner.num_pieces}: {len(real)} points done "
                "before (sweep.resume)")
            _record_done(program, real, run_dirs, record)
            continue
        _run_piece(program, runner, piece, real, cfgs, run_dirs, overrides, log, record, start_as == RESUME)
    log(f"sweep program {program.index} done | {len(points)} points | wall "
        f"{format_duration(time.perf_counter() - program_start)}")


def _run_piece(program: PointGroup, runner: VmappedProgram, piece: int, real: list[int], cfgs, run_dirs, overrides,
               log, record, resume: bool = False) -> None:
    """One piece: its points as one vmapped program, run by the one training loop (``run.loop.run_program``);
    ``resume``: continued from the points' newest checkpoints."""
    start = time.perf_counter()
    plan, sharded = runner.plan, runner.sharded
    if resume:
        plan = dataclasses.replace(plan, resume=True)
    pad = runner.piece_size - len(real)
    members = real + [real[-1]] * pad  # padding: copies whose results are dropped
    keys = [run_keys(cfgs[p].seed) for p in members]  # each point's (init key, evaluation key), as a single run's
    init_keys = jax.device_put(jnp.stack([k[0] for k in keys]), sharded)
    eval_keys = jax.device_put(jnp.stack([k[1] for k in keys]), sharded)
    hyper = jax.device_put(stack_trees([program.plans[program.points.index(p)].hyper for p in members]), sharded)
    state = runner.init(init_keys, hyper)
    compile_s = runner.compile(state, eval_keys)
    backend = runner.train_env.backend
    if piece == 0:
        points = program.points
        if runner.capped is not None:
            log(f"sweep program {program.index}: at most {runner.capped} points per piece, so that a piece's train "
                f"states ({runner.bytes_per_point / 2**20:.0f} MiB per point) take at most {MEMORY_FRACTION:.0%} of "
                f"the memory (set sweep.max_parallel to choose)")
        padding = runner.piece_size * runner.num_pieces - len(points)
        start_line = (
            f"sweep program {program.index}: {len(points)} points"
            f"{' (' + ', '.join(_varying(overrides, points)) + ')' if len(points) > 1 else ''} | env "
            f"{runner.train_env.name} ({backend}) | num_envs {runner.train_env.num_envs} | {plan.env_steps} env "
            f"steps each | {runner.num_pieces} piece(s) of {runner.piece_size} points"
            f"{f' ({padding} padding)' if padding else ''} | sweep axis sharded over {devices_of(state)} "
            f"{runner.platform} device(s) | "
            f"{buffer_note(state, ' per piece')}compile {compile_s:.1f} s"
        )
    else:
        start_line = f"sweep program {program.index} piece {piece + 1}/{runner.num_pieces}: {len(real)} points"

    def chunk(state):
        state, metrics = runner.compiled_chunk(state)
        return state, {k: np.asarray(v) for k, v in jax.device_get(metrics).items()}

    def evaluate(state, index):
        return jax.tree.map(np.asarray, runner.evaluate(state, eval_keys, index))

    def split(state):
        return [runner.point_state(state, i) for i in range(len(real))]

    def join(states):
        return runner.batched_state(states + [states[-1]] * pad)

    batch = Program(plan=plan, train_env=runner.train_env, state=state, chunk=chunk, evaluate=evaluate,
                         split=split, join=join, compile_s=compile_s, start_line=start_line,
                         # a sweep splits its points over the devices (sweep_devices), not one run's physics
                         summary={"devices": 1, "sweep_points": len(real), "sweep_devices": runner.num_devices})

    def diverged(i: int, error: Exception) -> None:
        log(f"sweep point {real[i]} ({' '.join(overrides[real[i]])}): {error}; the others go on")
        record(real[i], program, {"status": "diverged", "error": str(error), "wall_s": time.perf_counter() - start})

    point_cfgs = [_resumed(cfgs[p], run_dirs[p]) if resume else cfgs[p] for p in real]
    summaries = run_program(batch, point_cfgs, [run_dirs[p] for p in real], log,
                            on_diverged=diverged, start=start)
    for point, summary in zip(real, summaries, strict=True):
        if summary is not None:  # (None: diverged, recorded above)
            record(point, program, {"status": _status(summary), **summary})


def _varying(overrides: Sequence[Sequence[str]], points: Sequence[int]) -> list[str]:
    """The override keys whose values differ among ``points``."""
    values: dict[str, set[str]] = {}
    for point in points:
        for item in overrides[point]:
            key, _, value = item.partition("=")
            values.setdefault(key, set()).add(value)
    return [f"{k} x{len(v)}" for k, v in values.items() if len(v) > 1]
