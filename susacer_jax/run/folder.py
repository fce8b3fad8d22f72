"""A run folder: ``config.yaml``, ``evaluations.csv`` (rewritten atomically after every evaluation),
``metrics.csv`` (training diagnostics per evaluation interval) and, at the end, ``summary.json``.

Every file is written atomically, so a run killed at any moment leaves each file whole (the old or the new one).
"""

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from susacer_jax.analysis import scores
from susacer_jax.files import csv_text, write_atomic

# No wall-clock column: two runs with the same seed write identical files (wall time goes to metrics.csv).
# seconds: simulated time, step * the env's control step (env steps and seconds differ at env.time_scale > 1).
EVALUATION_COLUMNS = ("step", "seconds", "return_mean", "return_std", "episode_length_mean", "return_min",
                      "return_max")


class RunFolder:
    """The files of one run: config.yaml, evaluations.csv, metrics.csv, summary.json, each written atomically."""

    def __init__(self, path: str | os.PathLike, resolved_config: dict, dt: float):
        """dt: simulated seconds per env step (VecEnv.dt), for the ``seconds`` column."""
        self.path = Path(path)
        self.dt = float(dt)
        self.path.mkdir(parents=True, exist_ok=True)
        self.evaluations: list[dict] = []
        self.metrics: list[dict] = []
        write_atomic(self.path / "config.yaml", OmegaConf.to_yaml(OmegaConf.create(resolved_config)))

    def restore(self, evaluations: list[dict], metrics: list[dict]) -> None:
        """Set the rows back to those of a checkpoint (a resumed run) and rewrite both CSV files."""
        # Rows of a run checkpointed before the seconds column existed get it from their step.
        self.evaluations = [{"seconds": self._seconds(row["step"]), **row} for row in evaluations]
        self.metrics = []
        write_atomic(self.path / "evaluations.csv", csv_text(_columns(self.evaluations), self.evaluations))
        for row in metrics:
            self._write_metrics(row)

    def add_evaluation(self, step: int, returns, lengths, info: dict | None = None) -> dict:
        """Record one evaluation (returns, lengths: [episodes]; info: {name: [episodes]} the env's own parts of
        its steps, per-step means, written as ``env_<name>``, means over the episodes) and rewrite
        evaluations.csv."""
        returns = np.asarray(returns, np.float64)
        row = {
            "step": int(step),
            "seconds": self._seconds(step),
            "return_mean": float(returns.mean()),
            "return_std": float(returns.std()),
            "episode_length_mean": float(np.mean(lengths)),
            "return_min": float(returns.min()),
            "return_max": float(returns.max()),
            **{f"env_{name}": float(np.mean(values)) for name, values in (info or {}).items()},
        }
        self.evaluations.append(row)
        write_atomic(self.path / "evaluations.csv", csv_text(_columns(self.evaluations), self.evaluations))
        return row

    def _seconds(self, step: int) -> float:
        return round(int(step) * self.dt, 3)  # to the millisecond: dt is a float32 number of seconds

    def add_metrics(self, step: int, metrics: dict[str, float], **timing: float) -> dict:
        """Record one chunk's training metrics (the dict the agent's ``train_chunk`` returns); rewrite metrics.csv."""
        metrics = dict(metrics)
        episodes = metrics.pop("finished_episodes")
        return_sum = metrics.pop("finished_return_sum")
        row = {"step": int(step), "train_return_mean": return_sum / episodes if episodes else math.nan,
               "train_episodes": int(episodes), **{k: round(v, 4) for k, v in timing.items()}, **metrics}
        return self._write_metrics(row)

    def _write_metrics(self, row: dict) -> dict:
        self.metrics.append(row)
        write_atomic(self.path / "metrics.csv", csv_text(list(self.metrics[0]), self.metrics))
        return row

    def finish(self, **summary: Any) -> dict:
        """Write summary.json: final return and AULC of the evaluations so far, plus ``summary``."""
        steps = [r["step"] for r in self.evaluations]
        returns = [r["return_mean"] for r in self.evaluations]
        summary = {"final_return": scores.final_result(steps, returns),
                   "aulc": scores.aulc(steps, returns), **summary,
                   "num_evaluations": len(self.evaluations)}
        write_atomic(self.path / "summary.json", json.dumps(summary, indent=2) + "\n")
        return summary


def resolved_config(cfg: DictConfig, backend: str) -> dict:
    """The config as it ran: interpolations resolved and the env backend made explicit."""
    resolved = OmegaConf.to_container(cfg, resolve=True)
    resolved["env"]["backend"] = backend
    return resolved


def _columns(rows: list[dict]) -> list[str]:
    """Every key of the rows, in the order they first appear (rows of a run resumed from before a column existed
    have fewer)."""
    return list(dict.fromkeys([*EVALUATION_COLUMNS, *(key for row in rows for key in row)]))
