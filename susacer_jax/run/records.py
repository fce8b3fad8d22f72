"""A run folder read back: ``config.yaml``, ``evaluations.csv`` and, once finished, ``summary.json``
(``run/folder.py`` writes them), as one :class:`Run`: its curve on the clock of the env's own control step
(``env.time_scale``'s rules, ``susacer_jax.time_scale``), its config and whether it finished. :func:`find_runs`
finds the run folders at or below a path, :func:`campaign_budgets` a campaign root's grid budgets.

Input that cannot be read stops with a :class:`ReportError` naming the file (and line); a run that has not
evaluated yet is a :class:`NoEvaluationsError`, which the report skips. Grouping runs and their numbers are in
``susacer_jax.analysis.groups``; the tables and figures in ``susacer_jax.report``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from omegaconf import OmegaConf

from susacer_jax.analysis.groups import ReportError, config_number
from susacer_jax.config import ConfigError, updates_done
from susacer_jax.core.hold_schedules import CLOCKS
from susacer_jax.paths import config_group
from susacer_jax.time_scale import env_steps_per_budget_step, scaled_config, time_scale_of

EVALUATIONS = "evaluations.csv"
METRICS = "metrics.csv"
RETURN = "return_mean"
REQUIRED_COLUMNS = ("step", RETURN)
ENV_COLUMN_PREFIX = "env_"  # the env's own parts of its steps (run/folder.py)


class NoEvaluationsError(ReportError):
    """An evaluations.csv with a header but no rows yet (a run that just started): skipped with a warning."""


def _get(config: dict, dotted: str, default=None):
    """``config["a"]["b"]`` for ``"a.b"``; ``default`` if any level is missing."""
    node = config
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return default
        node = node[part]
    return node


@dataclass(frozen=True, eq=False)
class Run:
    """One training run read from its folder. ``steps`` [T] int64 steps of the env's own control step (env steps
    over ``env.time_scale``: simulated time, one clock for runs at every time scale), ``returns`` [T] float64."""

    path: Path
    config: dict
    steps: np.ndarray
    returns: np.ndarray
    finished: bool
    summary: dict | None = field(default=None, repr=False)
    dt: float | None = None  # simulated seconds per step of ``steps`` (the env's own control step), if recorded
    # evaluations.csv's env_<name> columns (the env's own parts of its steps, per-step means), [T] each; NaN
    # where a row lacks one (rows written before the column existed)
    columns: dict = field(default_factory=dict, repr=False)
    measure: str = RETURN  # what ``returns`` holds: the return, or the env_<name> column ``measuring`` chose
    # wall-clock seconds since the run began at each of ``steps`` (metrics.csv's wall_s, over resumes too; 0 at
    # step 0), [T]; None where the folder has no metrics.csv. NaN past its last metrics row.
    wall: np.ndarray | None = field(default=None, repr=False)

    def measuring(self, column: str) -> Run:
        """This run with ``returns`` replaced by one of its env_<name> columns (``--y``), every row of it."""
        if column == RETURN:
            return self
        if column not in self.columns:
            have = ", ".join(self.columns) or "none"
            raise ReportError(f"{self.path / EVALUATIONS}: no column '{column}' (its env_ columns: {have})")
        values = self.columns[column]
        if np.isnan(values).any():
            raise ReportError(f"{self.path / EVALUATIONS}: column '{column}' is empty in some rows")
        return dataclasses.replace(self, returns=values, measure=column)

    @property
    def env(self) -> str:
        return str(_get(self.config, "env.name"))

    @property
    def backend(self) -> str:
        return str(_get(self.config, "env.backend", "unknown"))

    @property
    def algo(self) -> str:
        return str(_get(self.config, "algo.name"))

    @property
    def e0(self):
        return config_number(_get(self.config, "algo.e0")) if self.algo.startswith("sus") else None

    @property
    def te(self):
        return config_number(_get(self.config, "algo.te")) if self.algo.startswith("sus") else None

    @property
    def seed(self):
        return _get(self.config, "seed")

    @property
    def time_scale(self) -> int:
        return time_scale_of(self.config)

    @property
    def total_timesteps(self) -> int | None:
        """The run's budget on the clock of ``steps`` (keep_in_seconds.budget=false budgets count env steps)."""
        total = config_number(_get(self.config, "total_timesteps"))
        if total is None or self.time_scale == 1:
            return total
        # steps count the env's own control steps, k env steps each; a budget counts env_steps_per_budget_step
        return round(total * env_steps_per_budget_step(self.config) / self.time_scale)

    def clock(self, clock: str, steps: np.ndarray | None = None) -> np.ndarray:
        """``steps`` (default: the run's own; [T] of the env's own control step) read on a sustain schedule's
        clock (``algo.schedule_clock``, docs/algorithm.md): env steps over all environments (``total``), env
        steps of one environment (``per_env``), or the gradient steps done by each evaluation (``updates``,
        counted as the training loop counts them). [T] float64."""
        env_steps = np.asarray(self.steps if steps is None else steps) * self.time_scale
        num_envs = config_number(_get(self.config, "num_envs"))
        if clock == "total":
            return env_steps.astype(np.float64)
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ReportError(f"{self.path / 'config.yaml'}: no num_envs, needed to read the run on the {clock} clock")
        if clock == "per_env":
            return env_steps / num_envs
        if clock != "updates":
            raise ReportError(f"clock={clock!r} must be one of {', '.join(CLOCKS)}")
        algo = scaled_config(OmegaConf.create(self.config)).algo
        if "updates_per_step" not in algo or "learning_starts" not in algo:
            raise ReportError(f"{self.path / 'config.yaml'}: algo {self.algo} has no replay ratio "
                              "(algo.updates_per_step, algo.learning_starts) to count its gradient steps")
        try:
            done = updates_done(env_steps, num_envs, float(algo.updates_per_step), int(algo.learning_starts))
        except ConfigError as error:
            raise ReportError(f"{self.path / 'config.yaml'}: {error}") from None
        return done.astype(np.float64)


def _read_config(folder: Path) -> dict:
    for candidate in (folder / "config.yaml", folder / ".hydra" / "config.yaml"):
        if candidate.is_file():
            try:
                config = yaml.safe_load(candidate.read_text()) or {}
            except yaml.YAMLError as error:
                raise ReportError(f"{candidate}: not valid YAML ({' '.join(str(error).split())})") from None
            if not isinstance(config, dict):
                raise ReportError(f"{candidate}: expected a mapping at the top level")
            for key in ("env.name", "algo.name"):
                if _get(config, key) is None:
                    raise ReportError(f"{candidate}: missing key '{key}'")
            return config
    raise ReportError(f"{folder}: no config.yaml next to {EVALUATIONS}")


def _read_evaluations(path: Path) -> tuple[np.ndarray, np.ndarray, float | None, dict[str, np.ndarray]]:
    """(steps, return_mean, simulated seconds per env step, {env_<name>: values}) of an evaluations.csv; the
    seconds are None where the file has no ``seconds`` column (run folders written before it existed) or no
    evaluation after step 0.

    A resumed run that evaluated a step again (its rows go back in steps): the later rows win.
    """
    seconds_per_step = None
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        header = reader.fieldnames or []
        for column in REQUIRED_COLUMNS:
            if column not in header:
                raise ReportError(
                    f"{path}: missing column '{column}' (header: {','.join(header) or 'empty'})"
                )
        rows: list[tuple[int, float, dict]] = []
        names = [column for column in header if column.startswith(ENV_COLUMN_PREFIX)]
        for line, row in enumerate(reader, start=2):
            _check_row(path, line, header, row)
            try:
                step, value = float(row["step"]), float(row["return_mean"])
            except (TypeError, ValueError):
                raise ReportError(f"{path}:{line}: step/return_mean not numbers: {row}") from None
            if not step.is_integer() or step < 0:
                raise ReportError(f"{path}:{line}: step must be a whole number >= 0, got {row['step']}")
            while rows and rows[-1][0] >= step:
                rows.pop()
            rows.append((int(step), value, {name: _float_or_nan(row.get(name)) for name in names}))
            if step > 0 and row.get("seconds") not in (None, ""):
                seconds_per_step = float(row["seconds"]) / step
    if not rows:
        raise NoEvaluationsError(f"{path}: no evaluations yet")
    steps, returns, extra = zip(*rows, strict=True)
    columns = {name: np.array([e[name] for e in extra], dtype=np.float64) for name in names}
    return np.asarray(steps, dtype=np.int64), np.asarray(returns, dtype=np.float64), seconds_per_step, columns


def _read_wall(path: Path, env_steps: np.ndarray) -> np.ndarray | None:
    """The wall-clock seconds of metrics.csv (``wall_s`` at the end of each chunk, carried over resumes) at each of
    ``env_steps``, linear between its rows and from 0 at step 0; None where there is no metrics.csv (or it has no
    wall_s). A resumed run's rows that go back in steps: the later rows win, as in evaluations.csv."""
    if not path.is_file():
        return None
    points: list[tuple[int, float]] = []
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        if not {"step", "wall_s"} <= set(reader.fieldnames or []):
            return None  # a metrics.csv from before wall_s was logged
        for line, row in enumerate(reader, start=2):
            try:
                step, wall = int(float(row["step"])), float(row["wall_s"])
            except (TypeError, ValueError):
                raise ReportError(f"{path}:{line}: step/wall_s not numbers: {row}") from None
            while points and points[-1][0] >= step:
                points.pop()
            points.append((step, wall))
    steps, walls = zip(*[(0, 0.0), *points], strict=True)
    return np.interp(env_steps, steps, walls, right=np.nan)


def _check_row(path: Path, line: int, header: list[str], row: dict) -> None:
    """A row of evaluations.csv must have one field per column, each a number or empty (a column the run did not
    have yet). A cut row (``3008,24.064,1``) would otherwise be read as a wrong return: the report stops at it."""
    fields = sum(v is not None for k, v in row.items() if k is not None) + len(row.get(None) or [])
    if fields != len(header):
        raise ReportError(f"{path}:{line}: {fields} fields, the header has {len(header)} (a cut or damaged row)")
    for column in header:
        text = row[column]
        if text != "":
            try:
                float(text)
            except ValueError:
                raise ReportError(f"{path}:{line}: {column}={text!r} is not a number") from None


def _float_or_nan(text: str | None) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def load_run(path) -> Run:
    """Read a run folder (or its evaluations.csv). Finished = has summary.json and reached total_timesteps."""
    folder = Path(path)
    if folder.name == EVALUATIONS:
        folder = folder.parent
    config = _read_config(folder)
    steps, returns, seconds_per_step, columns = _read_evaluations(folder / EVALUATIONS)
    wall = _read_wall(folder / METRICS, steps)
    try:
        k = time_scale_of(config)
        env_steps_per_budget_step(config)  # checks keep_in_seconds
    except ValueError as error:
        raise ReportError(f"{folder}: {error}") from None
    if k > 1:  # counted at the env's own control step, the clock budgets and intervals use (time_scale.py)
        steps = np.rint(steps / k).astype(np.int64)
    dt = None if seconds_per_step is None else seconds_per_step * k
    summary_path = folder / "summary.json"
    try:
        summary = json.loads(summary_path.read_text()) if summary_path.is_file() else None
    except json.JSONDecodeError as error:
        raise ReportError(f"{summary_path}: not valid JSON ({error})") from None
    total = config_number(_get(config, "total_timesteps"))
    if total is not None and not isinstance(total, int | float):
        raise ReportError(f"{folder}: total_timesteps is not a number: {total!r}")
    run = Run(path=folder, config=config, steps=steps, returns=returns, finished=False, summary=summary, dt=dt,
              columns=columns, wall=wall)
    budget = run.total_timesteps
    return dataclasses.replace(run, finished=summary is not None and (budget is None or steps[-1] >= budget))


def find_runs(paths: Iterable) -> list[Path]:
    """Run folders (folders with an evaluations.csv) at or below each path, sorted, without duplicates."""
    found: set[Path] = set()
    for path in map(Path, paths):
        if not path.exists():
            raise ReportError(f"{path}: no such file or folder")
        if path.is_file():
            if path.name == EVALUATIONS:
                found.add(path.parent.resolve())
            continue
        found.update(csv_path.parent.resolve() for csv_path in path.rglob(EVALUATIONS))
    return sorted(found)


def campaign_budgets(path: Path) -> list[int] | None:
    """The grid budgets of the campaign whose results root is ``path`` (``results/NAME`` with a
    ``susacer_jax/configs/campaign/NAME.yaml``), or None when ``path`` is not one."""
    spec_path = config_group("campaign") / f"{Path(path).name}.yaml"
    if not spec_path.is_file():
        return None
    spec = yaml.safe_load(spec_path.read_text()) or {}
    try:
        return sorted({int(float(grid["budget"])) for grid in spec["grids"]})
    except (KeyError, TypeError, ValueError):
        raise ReportError(f"{spec_path}: its grids have no readable budget") from None
