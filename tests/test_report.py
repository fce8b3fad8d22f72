"""End-to-end tests of susacer_jax.report on synthetic run folders, with numbers worked out by hand."""

import csv
import json
import math
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from susacer_jax import report
from susacer_jax.analysis import groups
from susacer_jax.run import records

REPO_ROOT = Path(__file__).resolve().parents[1]
GRID = [0, 600_000, 1_200_000, 1_800_000, 2_400_000, 3_000_000]  # every 6e5 up to the paper's 3e6
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def make_run(
    folder,
    *,
    env="hopper",
    backend="pybullet",
    algo="acer",
    seed=0,
    steps=GRID,
    returns,
    total=3_000_000,
    e0=None,
    te=None,
    finished=True,
    time_scale=None,
    dt=None,
    env_columns=None,
    algo_settings=None,
):
    """Write a run folder as the trainer does. ``e0`` / ``te`` are written verbatim into the YAML. ``steps`` are
    env steps (at ``time_scale`` k, k times the steps of the env's own control step)."""
    folder = Path(folder)
    folder.mkdir(parents=True)
    algo_lines = f"  name: {algo}\n" + (f"  e0: {e0}\n" if e0 is not None else "")
    algo_lines += f"  te: {te}\n" if te is not None else ""
    scale_line = f"  time_scale: {time_scale}\n" if time_scale is not None else ""
    algo_lines += "".join(f"  {k}: {v}\n" for k, v in (algo_settings or {}).items())
    (folder / "config.yaml").write_text(
        f"env:\n  name: {env}\n  backend: {backend}\n{scale_line}algo:\n{algo_lines}seed: {seed}\n"
        f"total_timesteps: {total}\neval:\n  interval: {steps[1] - steps[0] if len(steps) > 1 else 0}\n"
    )
    if dt is None:  # as run folders written before the seconds column
        lines = ["step,return_mean,return_std,episode_length_mean"]
        lines += [f"{s},{r},1.0,1000" for s, r in zip(steps, returns, strict=True)]
    else:  # dt: simulated seconds per env step
        lines = ["step,seconds,return_mean,return_std,episode_length_mean"]
        lines += [f"{s},{round(s * dt, 3)},{r},1.0,1000" for s, r in zip(steps, returns, strict=True)]
    for name, values in (env_columns or {}).items():  # {env_<name>: [one value per row]}
        lines = [f"{lines[0]},{name}", *(f"{line},{v}" for line, v in zip(lines[1:], values, strict=True))]
    (folder / "evaluations.csv").write_text("\n".join(lines) + "\n")
    if finished:
        summary = {
            "final_return": returns[-1],
            "aulc": 0.0,
            "env_steps": steps[-1],
            "wall_s": 1.0,
            "compile_s": 0.5,
            "env_steps_per_s": 100.0,
        }
        (folder / "summary.json").write_text(json.dumps(summary))
    return folder


SUSACER = {  # seed: returns on GRID
    0: [0, 500, 1000, 1500, 2000, 2500],  # midpoints 250 750 1250 1750 2250 -> AULC 1250
    1: [0, 600, 1200, 1800, 2400, 3000],  # midpoints 300 900 1500 2100 2700 -> AULC 1500
    2: [0, 100, 900, 1200, 1600, 2000],  # midpoints 50 500 1050 1400 1800 -> AULC 4800 / 5 = 960
}
ACER = {
    0: [0, 200, 400, 800, 1000, 1200],  # midpoints 100 300 600 900 1100 -> AULC 600
    1: [0, 400, 600, 1000, 1200, 1600],  # midpoints 200 500 800 1100 1400 -> AULC 800
}


@pytest.fixture
def runs_root(tmp_path):
    """A Hydra-like multirun tree on hopper/pybullet: 3 SusACER seeds, 2 ACER seeds, one SAC run cut short."""
    root = tmp_path / "multirun" / "2026-12-13"
    # the same T_E written three ways: YAML reads 3e5 as a string, 300000 as an int, 3.0e+5 as a float
    for seed, te in zip(SUSACER, ["3e5", "300000", "3.0e+5"], strict=True):
        make_run(root / "sus" / str(seed), algo="susacer", seed=seed, e0=2, te=te, returns=SUSACER[seed])
    for seed in ACER:
        make_run(root / "acer" / str(seed), algo="acer", seed=seed, returns=ACER[seed])
    make_run(root / "sac" / "0", algo="sac", steps=[0, 60_000, 120_000], returns=[0, 30, 90], finished=False)
    return tmp_path / "multirun"


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def pop_std(values):
    mean = sum(values) / len(values)
    return math.sqrt(sum((v - mean) ** 2 for v in values) / len(values))


def test_report_numbers_paper_columns_and_notes(runs_root, tmp_path, capsys):
    out = tmp_path / "report"
    assert report.main([str(runs_root), "--out", str(out)]) == 0
    rows = read_csv(out / "results.csv")
    assert list(rows[0]) == list(groups.TABLE_COLUMNS)
    assert [r["algo"] for r in rows] == ["susacer", "acer", "sac"]  # the paper's order
    sus, acer, sac = rows

    assert (sus["env"], sus["backend"], sus["e0"], sus["te"], sus["runs"], sus["steps"]) == (
        "hopper",
        "pybullet",
        "2",
        "300000",
        "3",
        "3000000",
    )
    assert float(sus["final_mean"]) == 2500.0  # (2500 + 3000 + 2000) / 3
    assert float(sus["final_std"]) == pytest.approx(math.sqrt((0 + 500**2 + 500**2) / 3), rel=1e-12)
    assert float(sus["aulc_mean"]) == pytest.approx((1250 + 1500 + 960) / 3, rel=1e-12)
    assert float(sus["aulc_std"]) == pytest.approx(pop_std([1250, 1500, 960]), rel=1e-12)
    paper_columns = ("paper_final_mean", "paper_final_std", "paper_aulc_mean", "paper_aulc_std")
    assert [float(sus[c]) for c in paper_columns] == [2551, 67, 2357, 113]
    assert sus["note"] == ""

    assert (acer["e0"], acer["te"], acer["runs"]) == ("", "", "2")
    assert (float(acer["final_mean"]), float(acer["final_std"])) == (1400.0, 200.0)
    assert (float(acer["aulc_mean"]), float(acer["aulc_std"])) == (700.0, 100.0)
    assert (float(acer["paper_final_mean"]), float(acer["paper_final_std"])) == (2230, 412)

    # cut short: reported at the steps it reached; AULC = ((0+30)/2*6e4 + (30+90)/2*6e4) / 1.2e5 = 37.5
    assert (sac["runs"], sac["steps"]) == ("1", "120000")
    assert (float(sac["final_mean"]), float(sac["final_std"])) == (90.0, 0.0)
    assert float(sac["aulc_mean"]) == 37.5
    assert "cut short at 120000 of 3000000" in sac["note"]
    assert (float(sac["paper_final_mean"]), float(sac["paper_final_std"])) == (1496, 664)

    md = (out / "results.md").read_text()
    (line,) = [row for row in md.splitlines() if row.startswith("| hopper | pybullet | susacer | 2 | 300000 |")]
    # Ours: mean ± std, then the IQM (3 runs: the mean) with its bootstrap interval; no paper number in the row.
    assert "| 3000000 | 2500 ± 408 | 2500 [" in line and "| 1237 ± 221 | 1237 [" in line and "2551" not in line
    # The paper's numbers stand in their own table, labelled with their budget.
    (paper_line,) = [row for row in md.splitlines() if row.startswith("| hopper | susacer | 2 | 300000 |")]
    assert paper_line == "| hopper | susacer | 2 | 300000 | 3000000 | 2551 ± 67 | 2357 ± 113 |"
    assert "cut short at 120000 of 3000000" in md and "at the paper's budget" in md
    assert "population std" in md
    assert "2551 ± 67" in capsys.readouterr().out
    assert not list(out.glob("*.tmp")) and not list(out.glob(".*"))  # atomic writes leave nothing behind


def test_plot_is_a_readable_png(runs_root, tmp_path):
    from matplotlib import image

    runs = [records.load_run(p) for p in records.find_runs([runs_root])]
    written = report.write_report(runs, tmp_path / "out")
    assert set(written) == {"results.csv", "results.md", "curves_hopper.png"}
    png = written["curves_hopper.png"]
    assert png.read_bytes()[:8] == PNG_MAGIC
    pixels = image.imread(png)
    assert pixels.shape[0] >= 300 and pixels.shape[1] >= 500
    assert pixels.std() > 0.01  # not a blank canvas


def test_group_with_different_lengths_uses_the_shortest_run_and_notes_backend(tmp_path):
    root = tmp_path / "runs"
    steps = [0, 30_000, 60_000, 90_000, 120_000]
    make_run(
        root / "a",
        env="walker2d",
        backend="mjx",
        seed=0,
        steps=steps,
        returns=[0, 10, 20, 30, 40],
        total=120_000,
    )
    make_run(
        root / "b",
        env="walker2d",
        backend="mjx",
        seed=1,
        steps=steps[:3],
        returns=[0, 20, 40],
        total=120_000,
        finished=False,
    )
    (row,) = groups.summary_table(groups.group_runs(records.load_run(p) for p in records.find_runs([root])))
    assert (row["runs"], row["steps"]) == (2, 60_000)
    assert (row["final_mean"], row["final_std"]) == (30.0, 10.0)  # finals 20 and 40 at the common step 6e4
    assert (row["aulc_mean"], row["aulc_std"]) == (15.0, 5.0)  # (5 + 15) / 2 = 10 and (10 + 30) / 2 = 20
    assert "seed 1 cut short at 60000 of 120000" in row["note"]
    assert "all runs compared at step 60000" in row["note"]
    # Another task (Brax's walker2d on MJX) gets no paper numbers: the paper's are PyBullet's.
    assert row["paper_final_mean"] is None and row["paper_steps"] is None and "paper" not in row["note"]


def test_susacer_paper_numbers_come_from_the_ablation_or_stay_blank(tmp_path):
    make_run(tmp_path / "a", algo="susacer", e0=4, te=100000, returns=SUSACER[0])
    make_run(tmp_path / "b", algo="susacer", e0=3, te=100000, returns=SUSACER[0])
    make_run(tmp_path / "c", env="humanoid", algo="sussac", e0=2, te=100000, returns=SUSACER[0])
    rows = groups.summary_table(groups.group_runs(records.load_run(p) for p in records.find_runs([tmp_path])))
    by_setting = {(r["env"], r["e0"]): r for r in rows}
    ablation = by_setting["hopper", 4]
    assert (ablation["paper_final_mean"], ablation["paper_final_std"]) == (2551.0, 133.0)
    assert (ablation["paper_aulc_mean"], ablation["paper_aulc_std"]) == (2273.0, 108.0)
    assert by_setting["hopper", 3]["paper_final_mean"] is None
    assert "no paper run with E0=3, T_E=100000" in by_setting["hopper", 3]["note"]
    assert by_setting["humanoid", 2]["paper_final_mean"] is None and by_setting["humanoid", 2]["note"] == ""


def test_paper_numbers_stand_only_beside_the_papers_own_setting(tmp_path):
    # SAC with white noise (the paper's) and with pink noise: the paper's SAC row (paper_results.csv, Hopper:
    # 1496 ± 664 at 3e6) belongs to the white group alone, and the paper table lists it once.
    for beta in (0, 1):
        for seed in (0, 1):
            make_run(tmp_path / f"sac{beta}" / str(seed), algo="sac", seed=seed, returns=ACER[seed],
                     algo_settings={"noise_beta": beta})
    rows = groups.summary_table(groups.group_runs(records.load_run(p) for p in records.find_runs([tmp_path])))
    by_setting = {r["setting"]: r for r in rows}
    assert set(by_setting) == {"algo.noise_beta=0", "algo.noise_beta=1"}
    assert (by_setting["algo.noise_beta=0"]["paper_final_mean"], by_setting["algo.noise_beta=0"]["paper_final_std"]) \
        == (1496.0, 664.0)
    assert by_setting["algo.noise_beta=1"]["paper_final_mean"] is None
    assert len(report.paper_table(rows)) == 3  # header, rule, the white group's row
    # A learning rate written as YAML 1.1 reads it ("3e-4" is a string there) matches the protocol's 3.0e-4 as a
    # number; 1e-4 does not.
    for lr in ("3e-4", "1e-4"):
        make_run(tmp_path / "lr" / lr, algo="sac", returns=ACER[0], algo_settings={"actor_lr": lr})
    paper_lr = records.load_run(tmp_path / "lr" / "3e-4")
    other_lr = records.load_run(tmp_path / "lr" / "1e-4")
    key = groups.GroupKey("hopper", "pybullet", "sac", None, None, 1, "algo.actor_lr=3e-4")
    assert groups.is_paper_setting(key, paper_lr)
    assert not groups.is_paper_setting(key._replace(setting="algo.actor_lr=1e-4"), other_lr)


def test_interval_subsamples_to_the_paper_grid(tmp_path):
    steps = list(range(0, 60_001, 10_000))
    make_run(tmp_path / "r", steps=steps, returns=[0, 1, 2, 3, 4, 5, 6], total=60_000)
    run = records.load_run(tmp_path / "r")
    stats = groups.group_stats(groups.GroupKey("hopper", "pybullet", "acer", None, None), [run], 30_000)
    assert stats.steps.tolist() == [0, 30_000, 60_000]
    assert stats.values.tolist() == [[0.0, 3.0, 6.0]]
    assert stats.aulcs.tolist() == [3.0]
    assert "paper numbers are at 3000000 steps" in stats.notes
    # a run evaluated less often than the grid keeps its own steps (bucket ends would move them)
    make_run(tmp_path / "coarse", steps=[0, 50_000, 100_000], returns=[0, 1, 2], total=100_000)
    coarse = records.load_run(tmp_path / "coarse")
    stats = groups.group_stats(groups.GroupKey("hopper", "pybullet", "acer", None, None), [coarse], 30_000)
    assert stats.steps.tolist() == [0, 50_000, 100_000]
    assert "not subsampled to 30000 steps (evaluated less often): seed 0" in stats.notes


def test_resumed_run_rows_that_go_back_are_replaced(tmp_path):
    folder = make_run(tmp_path / "r", steps=[0, 10, 20], returns=[0, 1, 2], total=20)
    with open(folder / "evaluations.csv", "a") as f:
        f.write("10,5,1.0,1000\n20,6,1.0,1000\n")  # resumed from the checkpoint at step 10
    run = records.load_run(folder)
    assert run.steps.tolist() == [0, 10, 20] and run.returns.tolist() == [0.0, 5.0, 6.0]
    assert run.finished and run.config["env"]["name"] == "hopper"


def test_empty_folder_exits_with_code_2(tmp_path, capsys):
    assert report.main([str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no run folders" in err
    done = subprocess.run(
        [sys.executable, "-m", "susacer_jax.report", str(tmp_path)],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2 and "no run folders" in done.stderr


def test_run_without_evaluations_yet_is_skipped_with_a_warning(tmp_path, capsys):
    make_run(tmp_path / "done", returns=ACER[0])
    (make_run(tmp_path / "new", seed=1, returns=ACER[1]) / "evaluations.csv").write_text("step,return_mean\n")
    assert report.main([str(tmp_path), "--out", str(tmp_path / "out")]) == 0
    assert "skipping" in capsys.readouterr().err
    assert read_csv(tmp_path / "out" / "results.csv")[0]["runs"] == "1"


def test_missing_column_names_the_file_and_the_column(tmp_path, capsys):
    folder = make_run(tmp_path / "r", returns=ACER[0])
    (folder / "evaluations.csv").write_text("step,return_std\n0,1.0\n")
    with pytest.raises(records.ReportError, match=r"evaluations\.csv: missing column 'return_mean'"):
        records.load_run(folder)
    assert report.main([str(tmp_path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(folder / "evaluations.csv") in err and "'return_mean'" in err


@pytest.mark.parametrize(
    ("last_row", "message"),
    [
        ("3008,24.064,1", r"evaluations\.csv:4: 3 fields, the header has 5 \(a cut or damaged row\)"),
        ("3008,24.064,14.39,1.0,1000,7", r"evaluations\.csv:4: 6 fields, the header has 5"),
        ("3008,24.064,14.39,1.0,10x0", r"evaluations\.csv:4: episode_length_mean='10x0' is not a number"),
    ],
)
def test_a_cut_or_damaged_row_stops_the_report_naming_file_and_line(tmp_path, capsys, last_row, message):
    """A row cut short after ``3008,24.064,1`` was once read as a final return of 1.0: now it stops the report (a
    run's record with a damaged row cannot be trusted, so it is not skipped either)."""
    folder = make_run(tmp_path / "r", steps=[0, 1504], returns=[0.0, 10.0], total=3008, dt=0.008)
    with open(folder / "evaluations.csv", "a") as f:
        f.write(last_row + "\n")
    with pytest.raises(records.ReportError, match=message):
        records.load_run(folder)
    assert report.main([str(tmp_path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{folder / 'evaluations.csv'}:4:" in err


# ---------------------------------------------------------------------------------------------------------------
# Statistics and budgets


def test_iqm_by_hand_and_bootstrap_intervals_as_scipy_computes_them():
    from scipy import stats as scipy_stats

    from susacer_jax.analysis import seed_statistics as statistics

    # Sorted: 1 2 3 4 5 6 10 100; a quarter (2 values) cut from each end leaves 3 4 5 6, whose mean is 4.5.
    assert statistics.iqm(np.array([10.0, 1, 2, 3, 100, 4, 5, 6])) == 4.5
    assert statistics.iqm(np.array([1.0, 2, 9])) == 4.0  # 3 values: nothing is cut
    samples = np.array([3.0, 7, 1, 8, 4, 4, 10, 2])
    expected = scipy_stats.bootstrap((samples,), lambda x, axis: scipy_stats.trim_mean(x, 0.25, axis=axis),
                                     n_resamples=2000, confidence_level=0.95, method="percentile",
                                     rng=np.random.default_rng(0))
    low, high = statistics.iqm_interval(samples)
    assert (low, high) == (expected.confidence_interval.low, expected.confidence_interval.high)
    assert low < statistics.iqm(samples) < high
    # One run: no interval; identical runs: a point.
    assert all(math.isnan(v) for v in statistics.iqm_interval(np.array([5.0])))
    assert statistics.iqm_interval(np.array([5.0, 5.0, 5.0])) == (5.0, 5.0)


def test_probability_of_improvement_by_hand():
    from susacer_jax.analysis import seed_statistics as statistics

    # Pairs (x, y): (3,1) win, (3,4) loss, (4,1) win, (4,4) tie: (2 + 0.5) / 4.
    assert statistics.probability_of_improvement(np.array([3.0, 4]), np.array([1.0, 4])) == 0.625
    low, high = statistics.improvement_interval(np.array([3.0, 4, 5]), np.array([1.0, 2, 4]))
    assert 0.0 <= low <= statistics.probability_of_improvement(np.array([3.0, 4, 5]), np.array([1.0, 2, 4])) <= high
    assert high == 1.0  # a resample of x's best runs against y's worst beats every pair


def test_budget_report_counts_runs_that_reached_each_budget_and_labels_the_paper(tmp_path):
    root = tmp_path / "results" / "paper_reduced"
    steps_long = [0, 100_000, 200_000, 300_000]
    for seed, returns in enumerate(([0, 900, 1200, 1500], [0, 700, 1000, 1300])):
        make_run(root / "hopper-susacer" / f"seed{seed}", algo="susacer", seed=seed, e0=2, te=300000,
                 steps=steps_long, returns=returns, total=300_000)
    make_run(root / "hopper-susacer" / "seed2", algo="susacer", seed=2, e0=2, te=300000, steps=[0, 100_000],
             returns=[0, 800], total=300_000, finished=False)  # still on its way to 3e5
    for seed, returns in enumerate(([0, 500], [0, 600], [0, 950])):
        make_run(root / "hopper-acer" / f"seed{seed}", algo="acer", seed=seed, steps=[0, 100_000], returns=returns,
                 total=100_000)
    assert records.campaign_budgets(root) == [100_000, 300_000]  # susacer_jax/configs/campaign/paper_reduced.yaml
    page = tmp_path / "docs" / "results.md"
    assert report.main([str(root), "--out", str(tmp_path / "out"), "--page", str(page)]) == 0
    rows = read_csv(tmp_path / "out" / "results.csv")
    at = {(r["budget"], r["algo"]): r for r in rows}
    # At 1e5: all three SusACER runs (the long ones cut there: finals 900, 700, 800) and the three ACER runs.
    assert at["100000", "susacer"]["seeds"] == "0 1 2" and float(at["100000", "susacer"]["final_mean"]) == 800.0
    assert float(at["100000", "acer"]["final_mean"]) == pytest.approx(2050 / 3)
    # At 3e5: the two runs that got there; ACER has none.
    assert at["300000", "susacer"]["seeds"] == "0 1" and float(at["300000", "susacer"]["final_mean"]) == 1400.0
    assert ("300000", "acer") not in at
    (poi,) = read_csv(tmp_path / "out" / "improvements.csv")
    # Finals 900 700 800 against 500 600 950: wins 2 + 2 + 2 of 9 pairs.
    assert (poi["budget"], poi["algo"], poi["baseline"]) == ("100000", "susacer", "acer")
    assert float(poi["final_poi"]) == pytest.approx(6 / 9)
    # Welch's t beside it: means 800 and 683.3 (a gap of +117) and the p-values of scipy's one-sided test.
    from scipy import stats as scipy_stats
    welch = scipy_stats.ttest_ind([900, 700, 800], [500, 600, 950], equal_var=False, alternative="greater")
    assert float(poi["final_welch_gap"]) == pytest.approx(800 - 2050 / 3)
    assert float(poi["final_welch_p_ahead"]) == pytest.approx(welch.pvalue)
    assert float(poi["final_welch_p_behind"]) == pytest.approx(1 - welch.pvalue)
    text = page.read_text()
    assert "Not yet at 300000 steps (left out here): hopper-susacer (pybullet) seed 2 (at 100000)" in text
    assert "at the paper's budget (3e6 steps, not 100000)" in text and "| 3000000 | 2551 ± 67 |" in text
    assert f"| susacer against acer | 3 vs 3 | +117 ({welch.pvalue:.3f}, {1 - welch.pvalue:.3f}) |" in text
    assert (page.parent / "results" / "curves_hopper_pybullet_100000.png").read_bytes().startswith(PNG_MAGIC)
    assert "](results/curves_hopper_pybullet_300000.png)" in text
    # Another page beside it keeps its figures in its own folder: neither overwrites the other's.
    other = page.parent / "verdict.md"
    assert report.main([str(root), "--out", str(tmp_path / "out2"), "--page", str(other)]) == 0
    assert "](verdict/curves_hopper_pybullet_300000.png)" in other.read_text()
    assert (page.parent / "verdict" / "curves_hopper_pybullet_300000.png").read_bytes().startswith(PNG_MAGIC)


def test_how_soon_each_run_reaches_a_return_and_p_sooner(tmp_path, capsys):
    """--threshold: per member and baseline, the first evaluation step at or above the return, "never" where no
    evaluation within the budget gets there (ranked after every run that does), and P(sooner) by hand."""
    steps = [0, 100, 200, 300]
    for seed, returns in enumerate(([0, 10, 50, 60], [0, 5, 20, 55], [0, 5, 10, 20])):  # 50 at 200, 300, never
        make_run(tmp_path / "hopper-susacer" / f"seed{seed}", algo="susacer", seed=seed, e0=2, te=100,
                 steps=steps, returns=returns, total=300)
    for seed, returns in enumerate(([0, 50, 50, 50], [0, 20, 60, 10])):  # 50 at 100 and 200 (then falls: still 200)
        make_run(tmp_path / "hopper-acer" / f"seed{seed}", steps=steps, returns=returns, total=300, seed=seed)
    out = tmp_path / "out"
    assert report.main([str(tmp_path), "--budget", "300", "--threshold", "50", "--out", str(out)]) == 0
    (row,) = read_csv(out / "reach.csv")
    assert (row["algo"], row["baseline"], row["threshold"]) == ("susacer", "acer", "50.0")
    assert row["steps"] == "200 300 never" and row["baseline_steps"] == "100 200"
    # Pairs (ours, theirs): (200, 100) later, (200, 200) tie, the rest later: 0.5 / 6.
    assert float(row["poi"]) == pytest.approx(0.5 / 6)
    text = (out / "results.md").read_text()
    assert "| susacer (sustained) over acer | 50 | 200 300 never | 100 200 | 0.08 [" in text
    assert report.main([str(tmp_path), "--threshold", "50", "--out", str(out)]) == 2
    assert "--threshold belongs to the tables per budget" in capsys.readouterr().err


def test_the_time_scale_legend_counts_runs_at_each_k():
    """A k with fewer seeds than another is named with its own count, not the smallest count for every k (stand-ins
    with only the two fields the label reads: ``runs`` and ``key.time_scale``)."""
    def group(k, seeds):
        return SimpleNamespace(runs=[None] * seeds, key=SimpleNamespace(time_scale=k))

    assert report.runs_per_k([group(1, 3), group(10, 3)]) == "n=3 per k"
    assert report.runs_per_k([group(1, 3), group(10, 1)]) == "n=3 at k=1, 1 at k=10"


def test_time_scaled_runs_share_one_clock_and_are_reported_against_k(tmp_path):
    """Runs at k = 1 and k = 3 of one setting: the k = 3 runs' env steps are three times the k = 1 ones, so they
    are counted on the env's own control step and reach the same budget; they group apart, the improvement is
    taken within each k, a table and a figure set the final return against k, and the paper's numbers stand
    beside the k = 1 PyBullet runs only."""
    grid = [0, 500, 1000]
    for k in (1, 3):
        for algo, shift in (("susacer", 100.0), ("acer", 0.0)):
            for seed in (0, 1):
                make_run(tmp_path / f"hopper-{algo}-k{k}" / f"seed{seed}", algo=algo, seed=seed,
                         steps=[s * k for s in grid], returns=[0.0, 10.0 * k, 20.0 * k + shift + seed], total=1000,
                         e0=2 if algo == "susacer" else None, te=300000 if algo == "susacer" else None,
                         time_scale=k, dt=0.0165 / k)
    runs = [records.load_run(p) for p in records.find_runs([tmp_path])]
    assert all(run.steps.tolist() == grid for run in runs) and all(run.finished for run in runs)
    written = report.write_budget_report(runs, [1000], tmp_path / "out")
    with open(written["results.csv"]) as f:
        rows = {(r["algo"], r["time_scale"]): r for r in csv.DictReader(f)}
    assert float(rows[("susacer", "3")]["final_mean"]) == pytest.approx(60 + 100 + 0.5)
    assert float(rows[("acer", "1")]["final_mean"]) == pytest.approx(20 + 0.5)
    assert rows[("acer", "1")]["paper_final_mean"] and not rows[("acer", "3")]["paper_final_mean"]
    with open(written["improvements.csv"]) as f:
        poi = {r["time_scale"]: float(r["final_poi"]) for r in csv.DictReader(f)}
    assert poi == {"1": 1.0, "3": 1.0}  # SusACER's runs beat ACER's at each k (by 100, within k)
    text = written["results.md"].read_text()
    assert "Return against the control step's fineness k" in text
    assert "| hopper | pybullet | susacer E0=2 T_E=300000 | 3 | 0 1 |" in text
    assert written["time_scale_hopper_pybullet_1000.png"].read_bytes().startswith(PNG_MAGIC)
    # Against simulated seconds: every run's clock step is the env's own 16.5 ms, whatever its k.
    assert all(run.dt == pytest.approx(0.0165, rel=1e-3) for run in runs)
    seconds = report.write_budget_report(runs, [1000], tmp_path / "by_seconds", x="seconds")
    assert seconds["curves_hopper_pybullet_1000.png"].read_bytes().startswith(PNG_MAGIC)
    old = records.load_run(make_run(tmp_path / "old" / "seed0", steps=grid, returns=[0.0, 1.0, 2.0], total=1000))
    assert old.dt is None
    with pytest.raises(records.ReportError, match="has no seconds column"):
        report.write_budget_report([old], [1000], tmp_path / "old_out", x="seconds")


def test_y_draws_an_env_column_and_names_a_missing_one(tmp_path, capsys):
    from matplotlib import image

    root = tmp_path / "runs"
    velocities = {0: [0.0, 0.5, 1.0, 1.5, 2.0, 2.5], 1: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]}
    for seed, values in velocities.items():
        make_run(root / f"sus{seed}", backend="spring", algo="susacer", e0=4, te=30000, seed=seed,
                 returns=SUSACER[seed], env_columns={"env_x_velocity": values, "env_reward_ctrl": [-0.1] * 6})
    runs = [records.load_run(p) for p in records.find_runs([root])]
    assert set(runs[0].columns) == {"env_x_velocity", "env_reward_ctrl"}
    measured = [run.measuring("env_x_velocity") for run in runs]
    stats = groups.group_stats(*next(iter(groups.group_runs(measured).items())))
    np.testing.assert_allclose(stats.values.mean(axis=0), [0.0, 0.3, 0.6, 0.9, 1.2, 1.5])
    np.testing.assert_allclose(sorted(stats.finals), [0.5, 2.5])

    out = tmp_path / "out"
    assert report.main([str(root), "--out", str(out), "--y", "env_x_velocity", "--budget", "1800000"]) == 0
    png = out / "env_x_velocity_hopper_1800000.png"
    assert png.read_bytes()[:8] == PNG_MAGIC and image.imread(png).std() > 0.01
    assert not (out / "results.md").exists()  # the column's curves only

    assert report.main([str(root), "--out", str(out), "--y", "env_progress"]) == 2
    error = capsys.readouterr().err
    assert "no column 'env_progress'" in error and "env_x_velocity, env_reward_ctrl" in error
    assert report.main([str(root), "--out", str(out), "--y", "env_x_velocity", "--page", str(tmp_path / "p.md")]) == 2


def test_a_run_folder_from_before_an_option_groups_with_the_options_default(tmp_path):
    """A sweep of a key added later (actor_output_scale) beside older runs that lack it: the older runs ran as the
    default (1.0) does, so they are that point's group; the new points are groups of their own."""
    root = tmp_path / "sweep"
    for seed in (0, 1):
        make_run(root / f"old{seed}", backend="spring", algo="susacer", e0=4, te=30000, seed=seed,
                 returns=ACER[seed], algo_settings={"actor_lr": 1e-4})
        for scale in (0.01, 0.1):
            make_run(root / f"s{scale}-{seed}", backend="spring", algo="susacer", e0=4, te=30000, seed=seed,
                     returns=SUSACER[seed], algo_settings={"actor_lr": 1e-4, "actor_output_scale": scale})
    grouped = groups.group_runs(records.load_run(p) for p in records.find_runs([root]))
    settings = {key.setting: sorted(run.path.name for run in runs) for key, runs in grouped.items()}
    assert settings == {"algo.actor_output_scale=0.01": ["s0.01-0", "s0.01-1"],
                        "algo.actor_output_scale=0.1": ["s0.1-0", "s0.1-1"],
                        "algo.actor_output_scale=1.0": ["old0", "old1"]}
    assert groups.algo_defaults("acer")["e0"] == 1.0  # acer.yaml over the susacer.yaml it names as its default
    assert groups.algo_defaults("acer")["actor_output_scale"] == 1.0 and groups.algo_defaults("nonesuch") == {}


def test_a_sweeps_points_are_groups_of_their_own_and_older_runs_do_not_split(tmp_path):
    root = tmp_path / "sweep"
    for seed in (0, 1):
        for normalize in ("true", "false"):
            make_run(root / f"n{normalize}{seed}", backend="spring", algo="susacer", e0=4, te=30000, seed=seed,
                     returns=SUSACER[seed] if normalize == "true" else ACER[seed],
                     algo_settings={"normalize_obs": normalize, "actor_lr": 1e-4})
        # ACER runs from before normalize_obs existed beside one that has it: they ran alike, one group
        make_run(root / f"acer{seed}", backend="spring", algo="acer", seed=seed, returns=ACER[seed],
                 algo_settings={"actor_lr": 1e-4})
    make_run(root / "acer2", backend="spring", algo="acer", seed=2, returns=ACER[0],
             algo_settings={"actor_lr": 1e-4, "normalize_obs": "false"})
    grouped = groups.group_runs(records.load_run(p) for p in records.find_runs([root]))
    settings = {(key.algo, key.setting): len(runs) for key, runs in grouped.items()}
    assert settings == {("susacer", "algo.normalize_obs=true"): 2, ("susacer", "algo.normalize_obs=false"): 2,
                        ("acer", ""): 3}
    stats = [groups.group_stats(key, runs) for key, runs in grouped.items()]
    rows = {s.label: groups.table_row(s) for s in stats}
    assert rows["susacer E0=4 T_E=30000 algo.normalize_obs=true"]["final_mean"] == (2500 + 3000) / 2
    assert rows["susacer E0=4 T_E=30000 algo.normalize_obs=false"]["final_mean"] == (1200 + 1600) / 2
    table = "\n".join(report.results_table(list(rows.values())))
    assert "| setting |" in table and "algo.normalize_obs=true" in table


def test_results_page_keeps_its_hand_written_reading(tmp_path):
    root = tmp_path / "results" / "paper_reduced"
    for seed in (0, 1):
        make_run(root / "hopper-acer" / f"seed{seed}", algo="acer", seed=seed, steps=[0, 100_000],
                 returns=[0, 500 + 100 * seed], total=100_000)
    make_run(root / "brax-hopper-acer" / "seed0", algo="acer", backend="spring", steps=[0, 100_000], returns=[0, 300],
             total=100_000)
    page = tmp_path / "docs" / "results.md"
    args = [str(root), "--out", str(tmp_path / "out"), "--page", str(page)]
    assert report.main(args) == 0
    assert report.READING_START not in page.read_text()  # a page without a reading gets none
    assert page.read_text().startswith("# Results\n")  # a new page's title
    # Brax's hopper and PyBullet's are different tasks: a figure each, the paper's lines only beside PyBullet's.
    for backend in ("pybullet", "spring"):
        assert f"](results/curves_hopper_{backend}_100000.png)" in page.read_text()
    reading = [report.READING_START, "", "ACER reaches 550 on hopper.", "", report.READING_END]
    text = page.read_text().replace("## At 100,000", "\n".join([*reading, "", "stale prose", "", "## At 100,000"]))
    page.write_text(text.replace("# Results", "# Hopper: ACER's seeds", 1))
    assert report.main(args) == 0
    lines = page.read_text().splitlines()
    assert lines[0] == "# Hopper: ACER's seeds"  # a title named by hand is kept
    start = lines.index(report.READING_START)
    assert lines[start:start + 5] == reading  # kept verbatim, before the tables
    assert "stale prose" not in lines  # everything outside the markers is regenerated
    assert lines.index("## At 100,000 env steps") > start
    assert "| 550 ± 50 |" in page.read_text()
    page.write_text(page.read_text().replace(report.READING_END, ""))  # opened and not closed: one line, no page
    before = page.read_text()
    assert report.main(args) == 2 and page.read_text() == before


def test_each_exploration_member_is_compared_with_its_white_baseline(tmp_path):
    """The exploration family's table: ACERAC (autocorrelated) against ACER, SusSAC (sustained) against SAC with the
    same noise, and coloured noise (algo.noise_beta=1) against the same algorithm with white noise; a SAC run folder
    from before the option existed (no noise_beta in its config) counts as white. P by hand from the finals."""
    steps, total = [0, 100_000], 100_000
    finals = {  # (algo, noise_beta or None: not in the config) -> finals of seeds 0, 1, 2
        ("acer", None): [1, 2, 4], ("acerac", None): [3, 4, 5],
        ("sac", None): [10, 20, 30], ("sac", 1): [15, 25, 35],
        ("sussac", 0): [5, 6, 7], ("sussac", 1): [40, 50, 60],
    }
    for (algo, beta), values in finals.items():
        for seed, final in enumerate(values):
            name = f"hopper-{algo}" + ("" if beta is None else f"-beta{beta}")
            make_run(tmp_path / name / f"seed{seed}", algo=algo, seed=seed, steps=steps, returns=[0, final],
                     total=total, algo_settings=None if beta is None else {"noise_beta": beta})
    runs = [records.load_run(folder) for folder in records.find_runs([tmp_path])]
    stats = [groups.group_stats(key, members) for key, members in groups.group_runs(runs).items()]
    rows = {(r["algo"], r["setting"], r["member"], r["baseline"], r["baseline_setting"]): r["final_poi"]
            for r in groups.improvements(stats, total)}
    # acerac 3 4 5 over acer 1 2 4: wins 2 + 2.5 + 3 of 9; sac-pink 15 25 35 over sac 10 20 30: 1 + 2 + 3 of 9.
    # SusSAC over SAC with the same noise: 5 6 7 vs 10 20 30 loses every pair, 40 50 60 vs 15 25 35 wins every one;
    # pink SusSAC over white SusSAC wins every pair.
    assert rows == {
        ("acerac", "", "autocorrelated", "acer", ""): pytest.approx(7.5 / 9),
        ("sac", "algo.noise_beta=1", "coloured", "sac", "algo.noise_beta=0"): pytest.approx(6 / 9),
        ("sussac", "algo.noise_beta=0", "sustained", "sac", "algo.noise_beta=0"): 0.0,
        ("sussac", "algo.noise_beta=1", "sustained", "sac", "algo.noise_beta=1"): 1.0,
        ("sussac", "algo.noise_beta=1", "coloured", "sussac", "algo.noise_beta=0"): 1.0,
    }
    # SusSAC's runs all white (its setting names no noise_beta) against SAC's, which differ in it: its white runs
    white = [run for run in runs if not (run.algo == "sussac" and run.config["algo"]["noise_beta"] == 1)]
    stats_white = [groups.group_stats(key, members) for key, members in groups.group_runs(white).items()]
    assert {(r["algo"], r["setting"], r["baseline_setting"]): r["final_poi"]
            for r in groups.improvements(stats_white, total) if r["algo"] == "sussac"} == {
        ("sussac", "", "algo.noise_beta=0"): 0.0}
    assert groups.noise_colour("algo.noise_beta=2.0 num_envs=4") == (2.0, "num_envs=4")
    assert groups.noise_colour("num_envs=4") == (0.0, "num_envs=4")
    # One place: the ACER family before the SAC family, sustained before autocorrelated before coloured.
    assert [(r["algo"], r["member"], r["setting"]) for r in groups.improvements(stats, total)] == [
        ("acerac", "autocorrelated", ""), ("sussac", "sustained", "algo.noise_beta=0"),
        ("sussac", "sustained", "algo.noise_beta=1"), ("sac", "coloured", "algo.noise_beta=1"),
        ("sussac", "coloured", "algo.noise_beta=1")]
    table = "\n".join(report.improvement_table(groups.improvements(stats, total)))
    assert "sac (coloured) over sac, white" in table and "acerac (autocorrelated) over acer" in table
    # each row names both groups' means: acerac 3 4 5 (mean 4) against acer 1 2 4 (7/3)
    assert "| acerac (autocorrelated) over acer | 3 vs 3 | 4, 2 | 0.83 [" in table


def test_runs_read_on_the_schedules_clocks_by_hand(tmp_path):
    """--x per_env and --x updates: a run's evaluation steps on the clocks of algo.schedule_clock, worked by hand.
    One env at one update per step learning from 10000 steps; 64 envs at 1/16 update per step (4 per vector
    step) from the same 10000 (the first learning cycle ends at 157 * 64 = 10048 steps); and 4 envs at 1/4 per step
    under env.time_scale=10, which trains at 1/40 per step (one update per 10 vector steps) from 1e5 env steps."""

    def run(name, steps, settings, num_envs, time_scale=None):
        folder = make_run(tmp_path / name / "seed0", algo="susacer", steps=steps, returns=[0.0] * len(steps),
                          total=steps[-1], e0=4, te=30000, algo_settings=settings, time_scale=time_scale)
        with open(folder / "config.yaml", "a") as f:
            f.write(f"num_envs: {num_envs}\n")
        return records.load_run(folder)

    ratio = {"learning_starts": 10000}
    one = run("one", [0, 9999, 10000, 40000], {**ratio, "updates_per_step": 1.0}, 1)
    assert one.clock("total").tolist() == [0, 9999, 10000, 40000]
    assert one.clock("per_env").tolist() == [0, 9999, 10000, 40000]
    assert one.clock("updates").tolist() == [0, 0, 1, 30001]
    flagship = run("flagship", [0, 10047, 10048, 480000, 2011072], {**ratio, "updates_per_step": 0.0625}, 64)
    assert flagship.clock("per_env").tolist() == pytest.approx([0, 156.984375, 157, 7500, 31423])
    # cycles 157..k learn, 4 updates each: 2011072 steps = 31423 cycles -> (31423 - 157 + 1) * 4 = 125068
    assert flagship.clock("updates").tolist() == [0, 0, 4, 4 * (7500 - 157 + 1), 125068]
    fine = run("fine", [0, 100000, 2000000], {**ratio, "updates_per_step": 0.25}, 4, time_scale=10)
    assert fine.steps.tolist() == [0, 10000, 200000]  # steps of the env's own control step; env steps are 10x
    # 2e6 env steps = 50000 cycles of 40; learning from cycle 1e5 / 40 = 2500
    assert fine.clock("updates").tolist() == [0, 1, 47501]
    assert fine.clock("per_env").tolist() == [0, 25000, 500000]
    written = report.write_budget_report([one, flagship], [40000], tmp_path / "out", x="updates")
    assert written["curves_hopper_pybullet_40000.png"].read_bytes().startswith(PNG_MAGIC)
    ppo = records.load_run(make_run(tmp_path / "ppo" / "seed0", algo="ppo", steps=[0, 10], returns=[0.0, 1.0],
                                    total=10))
    with pytest.raises(records.ReportError, match="no num_envs"):
        ppo.clock("updates")
    with open(ppo.path / "config.yaml", "a") as f:
        f.write("num_envs: 8\n")
    with pytest.raises(records.ReportError, match="no replay ratio"):
        records.load_run(ppo.path).clock("updates")


def test_wall_time_axis_reads_metrics_and_names_what_is_missing(tmp_path):
    """--x wall: each run's wall_s (metrics.csv, at chunk ends, 0 at step 0, the later rows of a resume winning)
    at its evaluations, averaged over the group's runs; a run without it is named."""
    grid = [0, 400, 800]
    runs = []
    for seed, walls in ((0, [(400, 10.0), (800, 20.0)]), (1, [(400, 30.0), (800, 99.0), (400, 31.0), (800, 42.0)])):
        folder = make_run(tmp_path / "acer" / f"seed{seed}", seed=seed, steps=grid, returns=[0.0, 1.0, 2.0],
                          total=800)
        rows = "".join(f"{step},0.0,{wall}\n" for step, wall in walls)
        (folder / "metrics.csv").write_text("step,train_return_mean,wall_s\n" + rows)
        runs.append(folder)
    loaded = [records.load_run(p) for p in runs]
    assert loaded[0].wall.tolist() == [0.0, 10.0, 20.0]
    assert loaded[1].wall.tolist() == [0.0, 31.0, 42.0]  # the resumed rows win
    (stats,) = [groups.group_stats(key, group) for key, group in groups.group_runs(loaded).items()]
    assert report._along(stats, "wall").tolist() == [0.0, 20.5, 31.0]
    written = report.write_report(loaded, tmp_path / "out", x="wall")
    assert written["curves_hopper.png"].read_bytes().startswith(PNG_MAGIC)
    (runs[0] / "metrics.csv").unlink()
    with pytest.raises(records.ReportError, match="no metrics.csv with wall_s"):
        report.write_report([records.load_run(runs[0]), loaded[1]], tmp_path / "out2", x="wall")
    (runs[0] / "metrics.csv").write_text("step,train_return_mean,wall_s\n400,0.0,10.0\n")  # stopped before 800
    with pytest.raises(records.ReportError, match="ends before evaluations.csv"):
        report.write_report([records.load_run(runs[0]), loaded[1]], tmp_path / "out3", x="wall")


def test_schedules_against_acer_and_the_best_fixed_schedule_chosen_per_measure(tmp_path):
    """Where SusACER ran other schedules than the fixed (linear) one: every SusACER group against ACER, and each
    other schedule against the linear group with the best mean on each measure (here a different group for the final
    result and for AULC). P by hand from finals and AULCs; a place with only the linear schedule gets no rows."""
    steps, total = [0, 50_000, 100_000], 100_000
    # (e0, te, schedule; None for ACER) -> (return at 5e4, finals of seeds 0-2); AULC = (2 mid + final) / 4
    groups_given = {
        (None, None, None): (1, [1, 2, 3]),
        (4, 30000, "linear"): (8, [2, 3, 4]),  # AULC 4.5, 4.75, 5: the best fixed on AULC
        (2, 120000, "linear"): (0, [5, 6, 7]),  # AULC 1.25, 1.5, 1.75; the best fixed on the final result
        (4, 30000, "population"): (0, [6, 7, 8]),  # AULC 1.5, 1.75, 2
        (4, 30000, "bandit"): (9, [4, 5, 6]),  # AULC 5.5, 5.75, 6
    }
    for (e0, te, schedule), (mid, finals) in groups_given.items():
        for seed, final in enumerate(finals):
            name = "acer" if schedule is None else f"susacer-{schedule}-{e0}-{te}"
            make_run(tmp_path / "hopper" / name / f"seed{seed}", backend="spring",
                     algo="acer" if schedule is None else "susacer", e0=e0, te=te, seed=seed, steps=steps,
                     returns=[0, mid, final], total=total,
                     algo_settings=None if schedule is None else {"schedule": schedule})
    for seed in (0, 1):  # ant: ACER and the linear schedule only, as the paper ran them
        make_run(tmp_path / "ant" / "acer" / f"seed{seed}", env="ant", backend="spring", seed=seed, steps=steps,
                 returns=[0, 1, 2], total=total)
        make_run(tmp_path / "ant" / "susacer" / f"seed{seed}", env="ant", backend="spring", algo="susacer", e0=4,
                 te=30000, seed=seed, steps=steps, returns=[0, 1, 3], total=total)
    runs = [records.load_run(folder) for folder in records.find_runs([tmp_path])]
    stats = [groups.group_stats(key, members) for key, members in groups.group_runs(runs).items()]
    rows = groups.schedule_comparisons(stats, total)
    assert {r["env"] for r in rows} == {"hopper"}
    got = {(r["group"], r["baseline_group"], r["best_by"]): (r["final_poi"], r["aulc_poi"]) for r in rows}
    label = "susacer E0={} T_E={} algo.schedule={}".format
    fixed_final, fixed_aulc = label(2, 120000, "linear"), label(4, 30000, "linear")
    population, bandit = label(4, 30000, "population"), label(4, 30000, "bandit")
    assert got == {
        # against ACER (finals 1 2 3, AULC 0.75 1 1.25); P counts a win 1 and a tie 1/2 over the 9 pairs
        (fixed_aulc, "acer", ""): (pytest.approx(7 / 9), 1.0),  # finals 2 3 4: 1.5 + 2.5 + 3
        (fixed_final, "acer", ""): (1.0, pytest.approx(8.5 / 9)),  # AULC 1.25 1.5 1.75: 2.5 + 3 + 3
        (population, "acer", ""): (1.0, 1.0),
        (bandit, "acer", ""): (1.0, 1.0),
        # population's finals 6 7 8 over 5 6 7 and its AULC 1.5 1.75 2 over 1.25 1.5 1.75: 1.5 + 2.5 + 3 each
        (population, fixed_final, "final"): (pytest.approx(7 / 9), pytest.approx(7 / 9)),
        (population, fixed_aulc, "aulc"): (1.0, 0.0),
        # bandit's finals 4 5 6 over 5 6 7: 0 + 0.5 + 1.5; over 2 3 4: 2.5 + 3 + 3; its AULC above every fixed run's
        (bandit, fixed_final, "final"): (pytest.approx(2 / 9), 1.0),
        (bandit, fixed_aulc, "aulc"): (pytest.approx(8.5 / 9), 1.0),
    }
    page = tmp_path / "page.md"
    assert report.main([str(tmp_path), "--budget", str(total), "--out", str(tmp_path / "out"), "--page",
                        str(page)]) == 0
    text = page.read_text()
    assert f"| {bandit} against the best fixed on aulc ({fixed_aulc}) | 3 vs 3 | 5, 3 | 0.94 [" in text
    assert (tmp_path / "out" / "schedules.csv").read_text().count("\n") == 1 + len(rows)
