"""What a run shows while it trains: TensorBoard scalars beside the CSV files, and progress on the console.

``logger.tensorboard`` writes ``RUN_DIR/tensorboard/`` (tensorboardX): every evaluation's return statistics under
``eval/``, every training metric of the interval (training return, losses, mean importance weight, fraction of
truncated weights, E_t, p_t, ...) under ``train/`` and the throughput under ``perf/``. ``logger.progress`` shows a
rich progress bar when stdout is a terminal and one plain line per evaluation otherwise (logs, tests, SLURM).
"""

import math
import socket
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

TENSORBOARD_FOLDER = "tensorboard"


def format_duration(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


def progress_line(step: int, total: int, steps_per_s: float, eta_s: float, evaluation: dict, metrics: dict,
                  updates: int) -> str:
    """The plain progress line of one evaluation interval."""
    hold = f" | E {metrics['expected_hold']:.2f}" if "expected_hold" in metrics else ""
    if "behaviour_hold" in metrics:  # a population or a bandit: the envs' mean E beside the target's
        hold += f" (envs {metrics['behaviour_hold']:.2f})"
    return (
        f"step {step:>9d}/{total} | {steps_per_s:8.0f} steps/s | ETA {format_duration(eta_s)} | "
        f"eval {evaluation['return_mean']:9.2f} ± {evaluation['return_std']:.2f} "
        f"(len {evaluation['episode_length_mean']:.0f}{motion(evaluation)}){hold} | updates {updates}"
    )


def sweep_line(step: int, total: int, steps_per_s: float, eta_s: float, evaluations: list[dict]) -> str:
    """The progress line of a sweep's evaluation interval: the points' mean return, its range, and the mean of the
    motion column (``motion``) where the rows have it. ``steps_per_s`` counts every point's steps."""
    returns = [row["return_mean"] for row in evaluations]
    moving = {column: float(np.mean([row[column] for row in evaluations])) for column, _ in MOTION_COLUMNS
              if all(column in row for row in evaluations)}
    return (f"step {step:>9d}/{total} | {steps_per_s:8.0f} steps/s over {len(evaluations)} points | ETA "
            f"{format_duration(eta_s)} | eval mean {np.mean(returns):9.2f} (min {np.min(returns):.2f}, max "
            f"{np.max(returns):.2f}{motion(moving)})")


# What tells walking from standing in an evaluation row, by env: the forward velocity (Brax), or the reward for
# progress towards the target per step (PyBullet's walkers).
MOTION_COLUMNS = (("env_x_velocity", "x vel"), ("env_progress", "progress/step"))


def motion(evaluation: dict) -> str:
    """", x vel 1.23" (or PyBullet's progress per step) when the evaluation row has it, else ""."""
    for column, label in MOTION_COLUMNS:
        if column in evaluation:
            return f", {label} {evaluation[column]:.2f}"
    return ""


class EventFile:
    """TensorBoard scalars in one events file, written in the caller's thread (tensorboardX's record format and
    protobufs, without its background writer): a write that fails, a full disk say, raises one OSError naming the
    file where it happens, instead of tracebacks from a writer thread."""

    def __init__(self, folder: Path, purge_step: int | None = None):
        from tensorboardX.proto.event_pb2 import Event, SessionLog
        from tensorboardX.record_writer import RecordWriter

        self._event = Event
        # The name TensorBoard looks for: events.out.tfevents.<seconds>.<host>
        self.path = folder / f"events.out.tfevents.{int(time.time()):010d}.{socket.gethostname()}"

        def open_file():
            folder.mkdir(parents=True, exist_ok=True)
            return RecordWriter(str(self.path))

        self._records = self._guard(open_file)
        self._write(Event(wall_time=time.time(), file_version="brain.Event:2"))
        if purge_step is not None:  # as tensorboardX's SummaryWriter(purge_step=...) marks a restart
            self._write(Event(step=purge_step, file_version="brain.Event:2"))
            self._write(Event(step=purge_step, session_log=SessionLog(status=SessionLog.START)))

    def add_scalar(self, tag: str, value: float, step: int) -> None:
        from tensorboardX.summary import scalar

        self._write(self._event(wall_time=time.time(), step=int(step), summary=scalar(tag, float(value))))

    def flush(self) -> None:
        self._guard(self._records.flush)

    def close(self) -> None:
        """Flush and close the file; it is closed even when the last write fails (the error is still raised)."""
        try:
            self.flush()
        finally:
            try:
                self._records.close()
            except OSError:
                pass  # the flush above has raised it, naming the file

    def _write(self, event: Any) -> None:
        self._guard(lambda: self._records.write(event.SerializeToString()))

    def _guard(self, write: Callable[[], Any]) -> Any:
        try:
            return write()
        except OSError as error:
            raise OSError(error.errno, error.strerror or str(error), str(self.path)) from None


class RunLogger:
    """TensorBoard writer and console progress of one run (host-side I/O only; nothing here touches JAX)."""

    def __init__(self, logger_cfg: Any, run_dir: str | Path, total_steps: int, start_step: int = 0,
                 log: Callable[[str], Any] = print, stream=None):
        self.total_steps = total_steps
        self.log = log
        self.show_progress = bool(logger_cfg.get("progress", True))
        self.writer = None
        if logger_cfg.get("tensorboard", True):
            # On resume, TensorBoard drops what an interrupted process wrote after the checkpoint (purge_step).
            self.writer = EventFile(Path(run_dir) / TENSORBOARD_FOLDER,
                                    purge_step=start_step + 1 if start_step else None)
        stream = sys.stdout if stream is None else stream
        self.bar = None
        if self.show_progress and stream.isatty():
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self.bar = Progress(TextColumn("[bold]train"), BarColumn(), MofNCompleteColumn(), TextColumn("steps"),
                                TimeRemainingColumn(), TextColumn("{task.description}"),
                                console=Console(file=stream), transient=False)
            self.task = self.bar.add_task("", total=total_steps, completed=start_step)
            self.bar.start()
            self.log = self.bar.console.print

    def evaluation(self, step: int, evaluation: dict, metrics: dict | None = None, steps_per_s: float = math.nan,
                   eta_s: float = math.nan, updates: int = 0) -> None:
        """Record one evaluation (a row of evaluations.csv) and the interval's metrics (a row of metrics.csv)."""
        if self.writer is not None:
            for name, value in evaluation.items():
                if name != "step":
                    self.writer.add_scalar(f"eval/{name}", value, step)
            for name, value in (metrics or {}).items():
                if name != "step" and isinstance(value, int | float) and math.isfinite(value):
                    self.writer.add_scalar(f"train/{name}", value, step)
            if math.isfinite(steps_per_s):
                self.writer.add_scalar("perf/env_steps_per_s", steps_per_s, step)
            self.writer.flush()
        if metrics is None or not self.show_progress:
            return
        if self.bar is not None:
            hold = f" E {metrics['expected_hold']:.2f}" if "expected_hold" in metrics else ""
            self.bar.update(self.task, completed=step, description=(
                f"{steps_per_s:.0f} steps/s | eval {evaluation['return_mean']:.2f} ± {evaluation['return_std']:.2f}"
                f"{hold}"))
        else:
            self.log(progress_line(step, self.total_steps, steps_per_s, eta_s, evaluation, metrics, updates))

    def close(self, quiet: bool = False) -> None:
        """Stop the progress bar and close the events file; ``quiet``: ignore a failed last write (the run is
        already stopping with an error)."""
        if self.bar is not None:
            self.bar.stop()
            self.bar = None
        if self.writer is not None:
            writer, self.writer = self.writer, None
            try:
                writer.close()
            except OSError:
                if not quiet:
                    raise


def events_from_files(run_dir: str | Path) -> Path | None:
    """Write a run's TensorBoard scalars from its evaluations.csv and metrics.csv: the ``eval/`` and ``train/``
    scalars it wrote while it trained (not ``perf/``, which the files do not hold). For run folders kept without
    their events (results/ commits the CSV files only). Returns the events file, or None where the folder already
    has one (it is left as it is)."""
    import csv

    run_dir = Path(run_dir)
    folder = run_dir / TENSORBOARD_FOLDER
    if folder.is_dir() and any(folder.glob("events.out.tfevents.*")):
        return None

    def rows(name: str) -> list[dict]:
        path = run_dir / name
        if not path.is_file():
            return []
        with open(path, newline="") as f:
            return [{k: _number(v) for k, v in row.items()} for row in csv.DictReader(f)]

    metrics = {int(row["step"]): row for row in rows("metrics.csv")}
    evaluations = rows("evaluations.csv")
    logger = RunLogger({"progress": False, "tensorboard": True}, run_dir, total_steps=0)
    try:
        for row in evaluations:
            logger.evaluation(int(row["step"]), row, metrics.get(int(row["step"])))
        path = logger.writer.path
    finally:
        logger.close()
    return path


def _number(text: str | None) -> float | str | None:
    try:
        return float(text)
    except (TypeError, ValueError):
        return text
