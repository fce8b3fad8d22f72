"""A learning curve's scores as the paper defines them (final result, AULC), the paper's evaluation grid, and
curves aligned over runs (pure numpy).

Conventions shared by every function here:

* ``steps``: 1-D array of the environment steps (env frames, not agent decisions, not gradient steps) at which
  an evaluation happened, strictly increasing, usually starting at 0. Shape ``[T]``.
* ``returns``: 1-D array of the evaluation returns at those steps (the mean undiscounted episode return over
  the evaluation episodes), same shape ``[T]``, in the environment's reward units.

Definitions (paper §5; the authors' released code, its plotting tool ``tools/visualise.py``; docs/algorithm.md,
"Choices where the paper is silent or the released code differs", row "evaluation"):

* *final result* = the return of the last evaluation;
* *AULC* = the area under the learning curve (trapezoid rule) divided by the length of the step range, i.e.
  the average evaluation return over training. On an even grid this is the mean over intervals of
  (v_k + v_{k+1})/2, which is what the released code computes;
* both are reported as mean ± std over runs, with the *population* std (ddof = 0), as ``np.std`` in the
  released code.
"""

from __future__ import annotations

import numpy as np

PAPER_TOTAL_TIMESTEPS = 3_000_000
PAPER_EVAL_INTERVAL = 30_000


def _as_int(name: str, value) -> int:
    """``value`` as an int, or ValueError if it is not a whole number (3e6 is fine, 2.5 is not)."""
    as_float = float(value)
    if not np.isfinite(as_float) or as_float != int(as_float):
        raise ValueError(f"{name} must be a whole number of environment steps, got {value!r}")
    return int(as_float)


def _curve(steps, returns) -> tuple[np.ndarray, np.ndarray]:
    """Validate one learning curve and return it as (steps, returns float64) arrays of shape [T]."""
    steps = np.asarray(steps)
    returns = np.asarray(returns, dtype=np.float64)
    if steps.ndim != 1 or returns.shape != steps.shape:
        raise ValueError(
            f"steps and returns must be 1-D of the same length, got {steps.shape} and {returns.shape}"
        )
    if steps.size == 0:
        raise ValueError("a learning curve needs at least one evaluation")
    if np.any(np.diff(steps) <= 0):
        raise ValueError("steps must be strictly increasing")
    return steps, returns


def evaluation_grid(total_timesteps, interval) -> np.ndarray:
    """Evaluation steps 0, interval, 2·interval, ..., total_timesteps as an int64 array.

    (3e6, 3e4) gives the paper's 101 points. If ``total_timesteps`` is not a multiple of ``interval``, the
    grid ends with one extra point at ``total_timesteps`` (the final evaluation at the end of training).
    """
    total = _as_int("total_timesteps", total_timesteps)
    step = _as_int("interval", interval)
    if step <= 0:
        raise ValueError(f"interval must be > 0, got {interval!r}")
    if total < 0:
        raise ValueError(f"total_timesteps must be >= 0, got {total_timesteps!r}")
    grid = np.arange(0, total + 1, step, dtype=np.int64)
    if grid[-1] != total:
        grid = np.append(grid, np.int64(total))
    return grid


def final_result(steps, returns) -> float:
    """The return of the last evaluation (the one at the largest step)."""
    _, returns = _curve(steps, returns)
    return float(returns[-1])


def steps_to_reach(steps, returns, threshold) -> float:
    """The first evaluation step whose return is at least ``threshold``; inf when no evaluation reaches it (a
    run that never gets there ranks after every run that does)."""
    steps, returns = _curve(steps, returns)
    reached = np.flatnonzero(returns >= threshold)
    return float(steps[reached[0]]) if reached.size else float("inf")


def aulc(steps, returns) -> float:
    """Normalised area under the learning curve = average evaluation return over training.

    sum_k (v_k + v_{k+1})/2 · (t_{k+1} − t_k) / (t_last − t_0), in return units. Works on uneven grids; on
    an even grid it is the mean of (v_k + v_{k+1})/2 (paper, released code). One evaluation gives its value.
    """
    steps, returns = _curve(steps, returns)
    if steps.size == 1:
        return float(returns[0])
    widths = np.diff(steps).astype(np.float64)
    heights = 0.5 * (returns[1:] + returns[:-1])
    return float(np.sum(heights * widths) / np.sum(widths))


def to_paper_grid(steps, returns, interval=PAPER_EVAL_INTERVAL) -> tuple[np.ndarray, np.ndarray]:
    """Subsample a curve to an ``interval`` grid as the released ``tools/visualise.py`` does.

    An evaluation at step t belongs to the bucket ((k − 1)·interval, k·interval] with k = ceil(t / interval).
    For each bucket the LAST evaluation is kept and moved to the bucket end k·interval (t = 0 is its own
    bucket and stays at 0). Buckets without an evaluation are absent; nothing is interpolated. Evaluations
    every 1e4 steps up to 3e6 with interval 3e4 give the paper's 101 points 0, 3e4, ..., 3e6.

    Returns (grid_steps [K], grid_returns [K]); integer steps stay integers.
    """
    steps, returns = _curve(steps, returns)
    width = _as_int("interval", interval)
    if width <= 0:
        raise ValueError(f"interval must be > 0, got {interval!r}")
    if steps[0] < 0:
        raise ValueError(f"steps must be >= 0, got {steps[0]}")
    if np.issubdtype(steps.dtype, np.integer):
        bucket = -(-steps // width)
    else:
        bucket = np.ceil(steps / width)
    last_in_bucket = np.append(bucket[1:] != bucket[:-1], True)
    return bucket[last_in_bucket] * width, returns[last_in_bucket]


def align_runs(step_arrays, return_arrays) -> tuple[np.ndarray, np.ndarray]:
    """Put runs' curves on one grid: the steps every run evaluated, up to the shortest run's last step.

    ``step_arrays`` / ``return_arrays``: sequences of R 1-D curves (possibly of different lengths and grids).
    Returns (steps [T], values [R, T]). Nothing is interpolated: a step some run did not evaluate is dropped.
    Raises ValueError if the runs share no step.
    """
    curves = [_curve(s, r) for s, r in zip(step_arrays, return_arrays, strict=True)]
    if not curves:
        raise ValueError("align_runs needs at least one run")
    last = min(s[-1] for s, _ in curves)
    common = curves[0][0][curves[0][0] <= last]
    for s, _ in curves[1:]:
        common = np.intersect1d(common, s, assume_unique=True)
    if common.size == 0:
        raise ValueError("the runs have no evaluation step in common")
    values = np.stack([r[np.isin(s, common)] for s, r in curves])
    return common, values


def mean_std_over_runs(values) -> tuple:
    """Mean and population std (ddof = 0, like ``np.std`` in the released code) over runs = axis 0.

    ``values``: shape [R] (one number per run) gives two floats; shape [R, T] gives two arrays of shape [T].
    One run gives std 0.
    """
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 0 or values.shape[0] == 0:
        raise ValueError("mean_std_over_runs needs at least one run along axis 0")
    return values.mean(axis=0), values.std(axis=0, ddof=0)
