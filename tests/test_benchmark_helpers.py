"""The benchmarks' own arithmetic: the update's FLOP floor (worked out by hand), the interleaved timing order and
the turn-taking and alternating order of the ours-vs-Brax training comparisons."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from against_brax import compare, summarize  # noqa: E402
from measure import interleaved_seconds, take_turns  # noqa: E402
from update import shape_timer, update_floor_flops, update_matmul_shapes  # noqa: E402


def test_update_floor_flops_by_hand():
    # Actor 28-256-256-8: forward 2 * (28*256 + 256*256 + 256*8) = 149504; backward twice that minus the first
    # layer's input gradient 2 * 28*256 = 14336: 284672. Critic 28-256-256-1: forward 2 * (7168 + 65536 + 256) =
    # 145920; backward 291840 - 14336 = 277504. n = 4: actor 4 forwards + 1 backward, critic 5 + 1.
    per_trajectory = (4 * 149504 + 284672) + (5 * 145920 + 277504)
    assert per_trajectory == 1_889_792
    assert update_floor_flops(4, batch=256, obs_dim=28, action_dim=8) == 256 * per_trajectory
    # n = 1: one actor forward, two critic forwards (s_0 and the bootstrap observation).
    assert update_floor_flops(1, batch=3, obs_dim=28, action_dim=8) == 3 * (149504 + 284672 + 2 * 145920 + 277504)


def test_update_matmul_shapes_by_hand():
    # obs 2, hidden (3,), action 1, n 1, batch 5. Actor 2-3-1 at n = 1 observation, critic 2-3-1 at n + 1 = 2.
    # Per network: forward (rows, 2, 3) and (rows, 3, 1); weight gradients at the batch (2, 5, 3) and (3, 5, 1);
    # the input gradient of the second layer only (5, 1, 3).
    shapes = update_matmul_shapes(1, batch=5, obs_dim=2, action_dim=1, hidden=(3,))
    backward = [(2, 5, 3), (3, 5, 1), (5, 1, 3)]
    expected = [(5, 2, 3), (5, 3, 1)] + backward + [(10, 2, 3), (10, 3, 1)] + backward
    assert sorted(shapes) == sorted(expected)


def test_shape_timer_runs_about_the_flops_asked_for():
    run, matmuls = shape_timer(8, 4, 2, flops_per_call=640)  # one matmul: 2 * 8 * 4 * 2 = 128 FLOPs
    assert matmuls == 5
    assert run() > 0


def test_interleaved_seconds_rotates_the_order_and_keeps_every_round():
    calls = []

    def timer(name, seconds):
        def run():
            calls.append(name)
            return seconds

        return run

    timers = {"a": timer("a", 1.0), "b": timer("b", 2.0), "c": timer("c", 3.0)}
    seconds = interleaved_seconds(timers, rounds=4)
    assert calls == ["a", "b", "c", "b", "c", "a", "c", "a", "b", "a", "b", "c"]
    assert seconds == {"a": [1.0] * 4, "b": [2.0] * 4, "c": [3.0] * 4}


def _recorder(calls, name, reports, rate=0.0, fail_at=None):
    """A stand-in for one trainer (this isolates the turn-taking and bookkeeping of compare / take_turns): it records
    each stretch of work it does between progress reports, and returns the fields summarize reads."""

    def run(env_name, seed, report):
        for k in range(reports):
            calls.append((name, seed, k))
            if k == fail_at:
                raise RuntimeError(f"{name} failed")
            report()
        calls.append((name, seed, "end"))
        return {"env_steps_per_s": rate + seed, "final_return": float(seed), "curve": [(0, 0.0)],
                "compile_s": 1.0, "steps_per_s_by_interval": [(10, rate + seed)]}

    return run


def test_take_turns_runs_one_side_at_a_time_between_reports():
    calls = []
    take_turns({"ours": lambda report: _recorder(calls, "ours", 2)("e", 0, report),
                "brax": lambda report: _recorder(calls, "brax", 2)("e", 0, report)})
    assert calls == [("ours", 0, 0), ("brax", 0, 0), ("ours", 0, 1), ("brax", 0, 1), ("ours", 0, "end"),
                     ("brax", 0, "end")]
    # A side with fewer reports finishes first; the other then runs on alone.
    calls.clear()
    take_turns({"brax": lambda report: _recorder(calls, "brax", 3)("e", 0, report),
                "ours": lambda report: _recorder(calls, "ours", 1)("e", 0, report)})
    assert calls == [("brax", 0, 0), ("ours", 0, 0), ("brax", 0, 1), ("ours", 0, "end"), ("brax", 0, 2),
                     ("brax", 0, "end")]


def test_take_turns_raises_a_sides_error_after_the_other_finishes():
    calls = []
    with pytest.raises(RuntimeError, match="brax failed"):
        take_turns({"ours": lambda report: _recorder(calls, "ours", 3)("e", 0, report),
                    "brax": lambda report: _recorder(calls, "brax", 3, fail_at=1)("e", 0, report)})
    assert calls == [("ours", 0, 0), ("brax", 0, 0), ("ours", 0, 1), ("brax", 0, 1), ("ours", 0, 2),
                     ("ours", 0, "end")]


def test_compare_alternates_which_side_starts_and_keeps_each_seeds_result():
    calls = []
    result = compare(["hopper"], [0, 1, 2], _recorder(calls, "ours", 1, 100.0), _recorder(calls, "brax", 1, 200.0))
    turns = lambda first, second, seed: [(first, seed, 0), (second, seed, 0), (first, seed, "end"),
                                         (second, seed, "end")]
    assert calls == turns("ours", "brax", 0) + turns("brax", "ours", 1) + turns("ours", "brax", 2)
    row = result["hopper"]
    assert row["first"] == ["ours", "brax", "ours"]
    assert row["ours"]["env_steps_per_s"] == 101.0 and row["brax"]["env_steps_per_s"] == 201.0
    assert row["steps_per_s_ratio"] == 101.0 / 201.0
    assert row["ours"]["final_returns"] == row["brax"]["final_returns"] == [0.0, 1.0, 2.0]


def test_summarize_median_of_pairs_leaves_out_each_seeds_first_interval():
    def run(rates):
        return {"env_steps_per_s": 1.0, "final_return": 0.0, "curve": [], "compile_s": 0.0,
                "steps_per_s_by_interval": [(10 * (i + 1), rate) for i, rate in enumerate(rates)]}

    # Pairs after the first interval: seed 0 (90/100, 120/100), seed 1 (100/200, 300/200) -> 0.9, 1.2, 0.5, 1.5;
    # their median is (0.9 + 1.2) / 2. The first intervals (1000 against 1) are left out.
    row = summarize({"ours": [run([1000, 90, 120]), run([1000, 100, 300])],
                     "brax": [run([1, 100, 100]), run([1, 200, 200])]})
    assert row["steps_per_s_ratio_pairs"] == pytest.approx([0.9, 1.2, 0.5, 1.5])
    assert row["steps_per_s_ratio_median_of_pairs"] == pytest.approx(1.05)
    assert row["steps_per_s_ratio_by_interval"] == pytest.approx([1000.0, 95 / 150, 210 / 150])


def test_update_benchmark_programs_run_and_move_the_parameters():
    # benchmarks/update.py builds its agent from a stand-in env spec; once the update read ``env.layout``, which
    # the spec lacked, and the benchmark failed before timing anything. This runs both of its programs (the whole
    # update and the networks alone) for two iterations at the benchmark's shapes.
    import jax
    import numpy as np
    from update import networks_scan, update_scan

    for build in (update_scan, networks_scan):
        body, carry = build(4)
        after = jax.jit(lambda c, body=body: jax.lax.scan(body, c, None, length=2)[0])(carry)
        before_leaves, after_leaves = jax.tree.leaves(carry), jax.tree.leaves(after)
        assert all(np.all(np.isfinite(np.asarray(x))) for x in after_leaves if np.issubdtype(x.dtype, np.floating))
        pairs = zip(before_leaves, after_leaves, strict=True)
        assert any(not np.array_equal(np.asarray(a), np.asarray(b)) for a, b in pairs)


def test_wall_clock_figures_by_hand():
    from wall_clock import at_budget, curve_on_grid, summarize

    # wall_s, env_steps, return, x_velocity at each evaluation
    a = np.array([[50.0, 0, 10.0, 0.0], [200.0, 1000, 300.0, 0.5], [500.0, 2000, 900.0, 1.5],
                  [950.0, 3000, 600.0, 1.0]])
    b = np.array([[80.0, 0, 20.0, 0.0], [400.0, 5000, 500.0, 1.0], [910.0, 9000, 700.0, 2.0]])
    assert at_budget(a, 900.0).tolist() == [500.0, 2000, 900.0, 1.5]  # the last evaluation at or before 900 s
    assert np.isnan(at_budget(b, 60.0)).all()  # none by then: still compiling
    np.testing.assert_array_equal(curve_on_grid(a, np.array([0.0, 50.0, 499.0, 1000.0])), [np.nan, 10, 300, 600])
    figures = summarize({("ant", "ppo"): [a, b], ("ant", "brax_ppo"): [b]}, budget_s=900.0)["ant"]
    # ppo at 900 s: seed a 900 (500 s), seed b 500 (400 s) -> 700; best within the budget: 900 and 500 -> 700
    assert figures["ppo"]["return_at_budget"] == 700.0 and figures["ppo"]["best_return"] == 700.0
    assert figures["ppo"]["x_velocity_at_budget"] == 1.25 and figures["ppo"]["at_budget_over_best"] == 1.0
    assert figures["brax_ppo"]["return_at_budget"] == 500.0
    assert figures["ratios"] == {"ppo/brax_ppo": 700.0 / 500.0}


def test_wall_clock_table_by_hand():
    from wall_clock import first_above, short_e, table

    a = np.array([[50.0, 0, 2500.0, 0.0], [200.0, 1000, 1500.0, 0.5], [500.0, 2000, 2400.0, 1.5],
                  [950.0, 3000, 3000.0, 1.0]])
    b = np.array([[80.0, 0, 20.0, 0.0], [400.0, 5000, 500.0, 1.0], [910.0, 9000, 700.0, 2.0]])
    # Step 0 is an untrained policy and does not count; past the budget does not either.
    assert first_above(a, 2000.0, 900.0) == 500.0 and np.isnan(first_above(b, 2000.0, 900.0))
    assert short_e(6045696) == "6.05e6" and short_e(132000.0) == "1.32e5"
    rows = table("ant", {"ppo": [a, b], "brax_sac": []}, 900.0).splitlines()
    assert rows[0].split(" | ")[5] == "first above 2000" and len(rows) == 3  # brax_sac has no runs: no row
    # at 900 s: 2400 (500 s) and 500 (400 s); bests within 900 s: 2500 (step 0) and 500
    assert rows[2] == ("| `ppo` (ours) | 2400 / 500 (1450) | 2500 / 500 (1500) | 0.96 / 1.00 (0.97) | 1.50 / 1.00 "
                       "| 500 s / never | 2.00e3 at 500 s / 5.00e3 at 400 s |")


def test_wall_clock_report_reads_only_the_stored_runs(tmp_path):
    from wall_clock import report, run_path, write_run

    # ppo seeds 0 and 2 stored, seed 1 not yet run; brax_ppo none.
    write_run(run_path(tmp_path, "hopper", "ppo", 0, 900.0), [(50.0, 0, 10.0, 0.0), (800.0, 1000, 300.0, 0.5)])
    write_run(run_path(tmp_path, "hopper", "ppo", 2, 900.0), [(60.0, 0, 20.0, 0.0), (700.0, 1000, 500.0, 1.5)])
    write_run(run_path(tmp_path, "hopper", "ppo", 1, 600.0), [(60.0, 0, 9999.0, 0.0)])  # another budget: left out
    figures = report(tmp_path, ["hopper"], ["ppo", "brax_ppo"], [0, 1, 2], 900.0)["hopper"]
    assert figures["ppo"]["seeds"] == 2 and figures["ppo"]["return_at_budget_by_seed"] == [300.0, 500.0]
    assert "brax_ppo" not in figures and figures["ratios"] == {}
    assert (tmp_path / "wall_clock_hopper_900s.png").stat().st_size > 0
    assert (tmp_path / "wall_clock_hopper_900s.md").read_text().count("`ppo`") == 1
