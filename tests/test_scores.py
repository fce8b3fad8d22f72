"""Unit tests of susacer_jax.analysis.scores against numbers worked out by hand."""

import math

import numpy as np
import pytest

from susacer_jax.analysis import scores


def test_paper_grid_has_101_points():
    grid = scores.evaluation_grid(3e6, 3e4)
    assert grid.shape == (101,)
    assert grid.dtype == np.int64
    assert grid[0] == 0 and grid[1] == 30_000 and grid[-1] == 3_000_000
    assert np.all(np.diff(grid) == 30_000)


def test_grid_ends_at_total_when_not_a_multiple():
    assert scores.evaluation_grid(100, 30).tolist() == [0, 30, 60, 90, 100]
    assert scores.evaluation_grid(0, 10).tolist() == [0]


@pytest.mark.parametrize("total, interval", [(100, 0), (100, -5), (-1, 10), (100, 2.5)])
def test_grid_rejects_bad_arguments(total, interval):
    with pytest.raises(ValueError, match=r"interval|total_timesteps"):
        scores.evaluation_grid(total, interval)


def test_final_result_and_aulc_on_a_small_curve():
    steps, returns = [0, 10, 20], [0, 10, 40]
    assert scores.final_result(steps, returns) == 40.0
    # ((0 + 10)/2 * 10 + (10 + 40)/2 * 10) / 20 = (50 + 250) / 20 = 15
    assert scores.aulc(steps, returns) == 15.0


def test_aulc_even_grid_is_mean_of_interval_midpoints():
    steps, returns = [0, 30, 60, 90], [1.0, 3.0, 2.0, 6.0]
    # midpoints 2, 2.5, 4 -> mean 8.5 / 3 (released code: mean over intervals of (v_k + v_{k+1})/2)
    assert scores.aulc(steps, returns) == pytest.approx(8.5 / 3, rel=1e-15)


def test_aulc_non_uniform_grid():
    steps, returns = [0, 10, 40], [0.0, 20.0, 20.0]
    # (0 + 20)/2 * 10 + (20 + 20)/2 * 30 = 100 + 600 = 700, over 40 steps
    assert scores.aulc(steps, returns) == 17.5
    # the plain mean of midpoints (uneven grid, wrong weights) would be (10 + 20) / 2 = 15
    assert scores.aulc(steps, returns) != 15.0


def test_aulc_of_one_point_is_that_point():
    assert scores.aulc([0], [7.0]) == 7.0
    assert scores.final_result([0], [7.0]) == 7.0


def test_curve_validation():
    with pytest.raises(ValueError, match="same length"):
        scores.aulc([0, 1], [1.0])
    with pytest.raises(ValueError, match="increasing"):
        scores.aulc([0, 20, 10], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="at least one"):
        scores.final_result([], [])


def test_to_paper_grid_keeps_the_last_evaluation_of_each_bucket():
    steps = np.arange(0, 3_000_001, 10_000)  # the released code's 1e4 evaluation grid, 301 points
    returns = steps / 10_000.0  # return = index, so the kept index is visible
    grid_steps, grid_returns = scores.to_paper_grid(steps, returns, 30_000)
    assert grid_steps.tolist() == scores.evaluation_grid(3e6, 3e4).tolist()
    # bucket (0, 3e4] holds 1e4, 2e4, 3e4 -> keeps 3e4 (index 3); bucket (3e4, 6e4] keeps 6e4 (index 6) ...
    assert grid_returns[:4].tolist() == [0.0, 3.0, 6.0, 9.0]
    assert grid_returns[-1] == 300.0
    assert np.issubdtype(grid_steps.dtype, np.integer)


def test_to_paper_grid_moves_off_grid_evaluations_to_the_bucket_end():
    # evaluations at uneven steps (e.g. a vectorised trainer that overshoots): 0, 25e3, 29e3, 31e3, 61e3
    steps, returns = [0, 25_000, 29_000, 31_000, 61_000], [0.0, 1.0, 2.0, 3.0, 4.0]
    grid_steps, grid_returns = scores.to_paper_grid(steps, returns, 30_000)
    assert grid_steps.tolist() == [0, 30_000, 60_000, 90_000]
    assert grid_returns.tolist() == [0.0, 2.0, 3.0, 4.0]


def test_to_paper_grid_float_steps_and_bad_interval():
    grid_steps, grid_returns = scores.to_paper_grid([0.0, 10.0, 20.0, 30.0], [5.0, 6.0, 7.0, 8.0], 20)
    assert grid_steps.tolist() == [0.0, 20.0, 40.0]
    assert grid_returns.tolist() == [5.0, 7.0, 8.0]
    with pytest.raises(ValueError, match="interval"):
        scores.to_paper_grid([0, 1], [0.0, 1.0], 0)


def test_mean_std_over_runs_is_population_std():
    mean, std = scores.mean_std_over_runs([1.0, 2.0, 6.0])
    assert mean == 3.0
    # ddof = 0: sqrt(((1-3)^2 + (2-3)^2 + (6-3)^2) / 3) = sqrt(14 / 3)
    assert std == pytest.approx(math.sqrt(14 / 3), rel=1e-15)
    assert scores.mean_std_over_runs([5.0]) == (5.0, 0.0)


def test_mean_std_over_runs_of_curves_is_per_step():
    mean, std = scores.mean_std_over_runs([[0.0, 2.0], [2.0, 2.0]])
    assert mean.tolist() == [1.0, 2.0]
    assert std.tolist() == [1.0, 0.0]
    with pytest.raises(ValueError):
        scores.mean_std_over_runs([])


def test_align_runs_cuts_to_the_shortest_run_and_common_steps():
    steps, values = scores.align_runs(
        [[0, 10, 20, 30], [0, 10, 20], [0, 5, 10, 20, 30]],
        [[0.0, 1.0, 2.0, 3.0], [0.0, 4.0, 5.0], [0.0, 9.0, 6.0, 7.0, 8.0]],
    )
    assert steps.tolist() == [0, 10, 20]
    assert values.tolist() == [[0.0, 1.0, 2.0], [0.0, 4.0, 5.0], [0.0, 6.0, 7.0]]
    with pytest.raises(ValueError, match="in common"):
        scores.align_runs([[0, 10], [5, 15]], [[0.0, 1.0], [0.0, 1.0]])


def test_steps_to_reach_is_the_first_evaluation_at_or_above_the_return():
    steps, returns = [0, 10, 20, 30], [-5.0, 7.0, 6.0, 9.0]
    assert scores.steps_to_reach(steps, returns, 7.0) == 10.0  # reached exactly, and not lost by the dip after it
    assert scores.steps_to_reach(steps, returns, 8.0) == 30.0
    assert scores.steps_to_reach(steps, returns, -10.0) == 0.0
    assert scores.steps_to_reach(steps, returns, 9.5) == math.inf  # never within the curve
