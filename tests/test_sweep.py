"""Sweeps as one vmapped program (susacer_jax.sweep), its Hydra launcher, the device mesh, submitit, the ablation,
and the files in susacer_jax/configs/sweep/.

Compile cost dominates here (each distinct program takes ~30-60 s to compile on 2 busy CPU cores, a few seconds
from JAX's persistent cache), so the tests share one 3-point sweep and one single run (module fixture), compile
one more batched program in this process (pieces of 2 points; the bad-key checks compile nothing) and one in a
subprocess (the 2-device mesh); the submitit jobs load the single run's program from the cache.

How equal is "the same run": vmap changes XLA's float32 rounding in the last bits (on the tiny config the
chunk-averaged losses of a sweep point and of the single run differ by at most 1.8e-7 relative, 1-2 ulp; on
hopper with 256-256 networks even the untrained policy's first evaluation differs by ~1e-7 relative), so
``assert_same_run`` checks the first evaluation (the untrained policy; a step count here) exactly and every later
evaluation and every training metric to rel 1e-5: 50x the measured rounding differences, and orders of magnitude
below the differences between sweep points (another seed or E_0 changes losses and returns by percents). A loss
is a mean of terms of size ~0.1-1 that nearly cancel (critic loss -0.0018), so metrics also pass within abs 1e-6
(measured: 2.6e-8 between the 2-device sweep and the in-process one, 1.4e-5 relative there). Over
this short run the rounding differences do not change any evaluation (the files are byte-identical today);
over long runs they grow as any perturbation of an RL run does, so long sweeps match single runs statistically.
"""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import CONFIG_DIR, TINY, compose_config, counting_traces
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from susacer_jax import report, sweep
from susacer_jax.config import ConfigError
from susacer_jax.run import checkpoint, programs
from susacer_jax.run.loop import train
from susacer_jax.run.plan import plan_run

REPO = Path(__file__).resolve().parents[1]
POINTS = [("0", "2"), ("1", "4"), ("2", "2")]  # (seed, algo.e0); the single run is POINTS[1]
SINGLE = 1
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _configs(points=POINTS, *extra):
    return [compose_config(*TINY, f"seed={seed}", f"algo.e0={e0}", *extra) for seed, e0 in points]


def _read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def assert_same_run(ours: Path, theirs: Path, rel: float = 1e-5) -> None:
    """Same evaluations (the first exactly) and training metrics, up to vmap's float rounding (module docstring)."""
    ours_evals, theirs_evals = _read_csv(ours / "evaluations.csv"), _read_csv(theirs / "evaluations.csv")
    assert ours_evals[0] == theirs_evals[0]
    assert [r["step"] for r in ours_evals] == [r["step"] for r in theirs_evals]
    for a, b in zip(ours_evals[1:], theirs_evals[1:], strict=True):
        assert {k: float(v) for k, v in a.items()} == pytest.approx({k: float(v) for k, v in b.items()}, rel=rel)
    ours_metrics, theirs_metrics = _read_csv(ours / "metrics.csv"), _read_csv(theirs / "metrics.csv")
    assert len(ours_metrics) == len(theirs_metrics) and list(ours_metrics[0]) == list(theirs_metrics[0])
    for a, b in zip(ours_metrics, theirs_metrics, strict=True):
        numbers = [{k: float(v) for k, v in row.items() if k not in ("wall_s", "train_s")} for row in (a, b)]
        assert numbers[0] == pytest.approx(numbers[1], rel=rel, abs=1e-6)


def _stderr_lines(result):
    # Only the import-time notices of brax/mujoco may precede our line (as in test_train).
    noise = ("Failed to import", "UserWarning", "warnings.warn")
    return [line for line in result.stderr.splitlines() if line.strip() and not any(n in line for n in noise)]


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """One unchunked 3-point sweep and the single run of POINTS[SINGLE]."""
    root = tmp_path_factory.mktemp("sweep")
    single = root / "single"
    train(_configs()[SINGLE], single, log=lambda *_: None)
    logs = []
    dirs = [root / "grid" / str(i) for i in range(len(POINTS))]
    with counting_traces(programs) as counts:
        summaries = sweep.run_sweep(_configs(), dirs, None, log=logs.append)
    traces = dict(counts)
    return {"root": root, "single": single, "dirs": dirs, "summaries": summaries, "logs": logs, "traces": traces}


def test_a_sweep_point_resumes_as_a_single_run(swept, tmp_path):
    """A sweep point's folder is a run folder: resume=POINT continues it (here extended by one evaluation)."""
    import shutil

    point = tmp_path / "point"
    shutil.copytree(swept["dirs"][SINGLE], point)
    task = [f"resume={point}", "total_timesteps=1600"]
    cfg = checkpoint.resume_config(point, task, compose_config(*TINY, *task))
    messages = []
    train(cfg, point, log=messages.append)
    assert any("resuming" in m and "step 1200" in m for m in messages)
    before = _read_csv(swept["dirs"][SINGLE] / "evaluations.csv")
    after = _read_csv(point / "evaluations.csv")
    assert after[: len(before)] == before and [int(r["step"]) for r in after[len(before):]] == [1600]


def test_a_sweep_stops_at_stop_after_and_each_point_resumes(swept, tmp_path):
    """checkpoint.stop_after stops every point of a piece at the same checkpoint; each point's folder then resumes
    on its own to the end (through the same loop), with the sweep point's evaluations up to there."""
    dirs = [tmp_path / str(i) for i in range(len(POINTS))]
    summaries = sweep.run_sweep(_configs(POINTS, "checkpoint.stop_after=0.001"), dirs, log=lambda *_: None)
    assert [s["status"] for s in summaries] == ["stopped"] * len(POINTS)
    assert all([s for s, _ in checkpoint.checkpoint_steps(d)] == [400] for d in dirs)
    point = dirs[SINGLE]
    task = [f"resume={point}", "checkpoint.stop_after=null"]
    train(checkpoint.resume_config(point, task, compose_config(*TINY, *task)), point, log=lambda *_: None)
    ours, swept_rows = _read_csv(point / "evaluations.csv"), _read_csv(swept["dirs"][SINGLE] / "evaluations.csv")
    assert ours[:2] == swept_rows[:2] and [r["step"] for r in ours] == [r["step"] for r in swept_rows]


def test_a_stopped_sweep_resumes_as_one_program_and_a_finished_one_is_skipped(swept, tmp_path):
    """sweep.resume: the stopped sweep continues in its folders as one vmapped program, to the evaluations and
    metrics of the uninterrupted sweep; called again, its finished piece is skipped (nothing compiled); a point
    folder of another config, or a piece whose points are not at one place, stops it with one line."""
    import shutil

    dirs = [tmp_path / str(i) for i in range(len(POINTS))]
    stopped = sweep.run_sweep(_configs(POINTS, "checkpoint.stop_after=0.001"), dirs, log=lambda *_: None)
    assert [s["status"] for s in stopped] == ["stopped"] * len(POINTS)
    logs = []
    summaries = sweep.run_sweep(_configs(), dirs, resume=True, log=logs.append)
    assert [s["status"] for s in summaries] == ["completed"] * len(POINTS)
    assert sum("resuming" in m and "(step 400," in m for m in logs) == len(POINTS)
    for ours, theirs in zip(dirs, swept["dirs"], strict=True):
        assert (ours / "evaluations.csv").read_text() == (theirs / "evaluations.csv").read_text()
        assert_same_run(ours, theirs, rel=1e-6)
    before = [(d / "evaluations.csv").read_text() for d in dirs]
    logs = []
    with counting_traces(programs) as traces:
        again = sweep.run_sweep(_configs(), dirs, resume=True, log=logs.append)
    assert not traces and any("3 points done before" in m for m in logs)
    assert [s["final_return"] for s in again] == [s["final_return"] for s in summaries]
    assert [(d / "evaluations.csv").read_text() for d in dirs] == before
    with pytest.raises(ConfigError, match=r"^sweep\.resume: .*/1 ran with algo\.e0=4(\.0)?, this sweep gives 8"):
        sweep.run_sweep(_configs([("0", "2"), ("1", "8"), ("2", "2")]), dirs, resume=True, log=lambda *_: None)
    (dirs[2] / "summary.json").unlink()
    for _, path in checkpoint.checkpoint_steps(dirs[2]):
        shutil.rmtree(path)
    with pytest.raises(ConfigError, match=r"^sweep\.resume: the points of one piece must all be done") as error:
        sweep.run_sweep(_configs(), dirs, resume=True, log=lambda *_: None)
    assert "\n" not in str(error.value)


def test_a_resumed_sweep_leaves_out_a_point_that_diverged_before(swept, tmp_path):
    """sweep.resume with a point that diverged in the earlier call (as sweep_summary.json records it; written here
    by hand, which isolates the resume's bookkeeping from how a run diverges): the other points of its piece
    continue as one program, padding in its place, to the uninterrupted sweep's evaluations; the diverged point's
    folder is left as it was and its row stays "diverged" with its error."""
    dirs = [tmp_path / str(i) for i in range(len(POINTS))]
    sweep.run_sweep(_configs(POINTS, "checkpoint.stop_after=0.001"), dirs, log=lambda *_: None)
    summary_path = tmp_path / f"{sweep.SUMMARY_NAME}.json"
    summary = json.loads(summary_path.read_text())
    error = "training diverged at step 800: critic_loss = nan"
    summary["points"][1].update(status="diverged", error=error)
    summary_path.write_text(json.dumps(summary))
    assert set(sweep.diverged_before(tmp_path, dirs)) == {1}
    before = {path.name: path.read_bytes() for path in dirs[1].iterdir() if path.is_file()}
    logs = []
    summaries = sweep.run_sweep(_configs(), dirs, resume=True, log=logs.append)
    assert [s["status"] for s in summaries] == ["completed", "diverged", "completed"]
    assert summaries[1]["error"] == error and any("diverged before" in m for m in logs)
    for i in (0, 2):
        assert (dirs[i] / "evaluations.csv").read_text() == (swept["dirs"][i] / "evaluations.csv").read_text()
    assert {path.name: path.read_bytes() for path in dirs[1].iterdir() if path.is_file()} == before
    rows = json.loads(summary_path.read_text())["points"]
    assert [(r["status"], r["error"]) for r in rows][1] == ("diverged", error)


def test_a_host_backend_sweep_resumes_point_by_point(tmp_path):
    """A host simulator's points run one at a time; with sweep.resume each continues from its own checkpoint and a
    finished one is skipped (MuJoCo's inverted pendulum, two points)."""
    points = [("0", "2"), ("1", "4")]
    host = ("env.backend=mujoco", "num_envs=2", "eval.episodes=1")
    dirs = [tmp_path / str(i) for i in range(len(points))]
    stopped = sweep.run_sweep(_configs(points, *host, "checkpoint.stop_after=0.001"), dirs, log=lambda *_: None)
    assert [s["status"] for s in stopped] == ["stopped", "stopped"]
    logs = []
    summaries = sweep.run_sweep(_configs(points, *host), dirs, resume=True, log=logs.append)
    assert [s["status"] for s in summaries] == ["completed", "completed"]
    assert sum("resuming" in m and "(step 400," in m for m in logs) == 2
    assert all([r["step"] for r in _read_csv(d / "evaluations.csv")] == ["0", "400", "800", "1200"] for d in dirs)
    logs = []
    again = sweep.run_sweep(_configs(points, *host), dirs, resume=True, log=logs.append)
    assert [s["final_return"] for s in again] == [s["final_return"] for s in summaries]
    assert not any("resuming" in m for m in logs)


def test_sweep_point_equals_the_single_run(swept):
    point, single = swept["dirs"][SINGLE], swept["single"]
    assert_same_run(point, single)
    # The same run folder format, through the same loop: files (checkpoints and TensorBoard events included),
    # config, metrics columns, summary fields.
    assert {p.name for p in point.iterdir()} == {p.name for p in single.iterdir()}
    assert [s for s, _ in checkpoint.checkpoint_steps(point)] == [s for s, _ in checkpoint.checkpoint_steps(single)]
    assert yaml.safe_load((point / "config.yaml").read_text()) == yaml.safe_load((single / "config.yaml").read_text())
    assert list(_read_csv(point / "metrics.csv")[0]) == list(_read_csv(single / "metrics.csv")[0])
    ours_summary = json.loads((point / "summary.json").read_text())
    theirs_summary = json.loads((single / "summary.json").read_text())
    assert set(ours_summary) >= set(theirs_summary)
    for key in ("final_return", "aulc", "env_steps", "updates", "num_evaluations"):
        assert ours_summary[key] == theirs_summary[key], key
    # Different points really are different runs, beyond the tolerance.
    with pytest.raises(AssertionError):
        assert_same_run(swept["dirs"][0], point)
    with pytest.raises(AssertionError):
        assert_same_run(swept["dirs"][2], swept["dirs"][0])
    # One program, compiled once; the log says so.
    assert swept["traces"] == {"train_chunk": 1, "evaluate": 1}
    assert swept["logs"][0] == "sweep | 3 points as one vectorised program"
    assert any("1 piece(s) of 3 points" in line and "sharded over 1 cpu device(s)" in line for line in swept["logs"])


def test_sweep_summary_lists_every_point(swept):
    rows = _read_csv(swept["root"] / "grid" / "sweep_summary.csv")
    assert [int(r["point"]) for r in rows] == [0, 1, 2]
    assert [r["overrides"] for r in rows] == ["algo.e0=2 seed=0", "algo.e0=4 seed=1", "algo.e0=2 seed=2"]
    assert [(r["seed"], float(r["algo.e0"])) for r in rows] == [("0", 2.0), ("1", 4.0), ("2", 2.0)]
    for row, summary, folder in zip(rows, swept["summaries"], swept["dirs"], strict=True):
        assert row["status"] == summary["status"] == "completed"
        assert float(row["final_return"]) == summary["final_return"] == float(
            _read_csv(folder / "evaluations.csv")[-1]["return_mean"])
        assert float(row["aulc"]) == pytest.approx(summary["aulc"])
        assert float(row["wall_s"]) > 0 and row["run_dir"] == str(folder)
    data = json.loads((swept["root"] / "grid" / "sweep_summary.json").read_text())
    assert len(data["points"]) == 3 and data["wall_s"] > 0


@pytest.mark.slow  # a long system test: .ci/run runs it after the default test command
def test_chunked_sweep_matches_unchunked(swept, tmp_path):
    logs = []
    dirs = [tmp_path / str(i) for i in range(len(POINTS))]
    with counting_traces(programs) as traces:
        sweep.run_sweep(_configs(), dirs, max_parallel=2, log=logs.append)
    # 2 pieces of 2 points (the second padded with a copy of its point), one compilation for both.
    assert any("2 piece(s) of 2 points (1 padding)" in line for line in logs), logs
    assert traces == {"train_chunk": 1, "evaluate": 1}
    for ours, theirs in zip(dirs, swept["dirs"], strict=True):
        assert_same_run(ours, theirs)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["0", "1", "2", "sweep_summary.csv", "sweep_summary.json"]


def test_bad_sweep_value_is_one_line_before_compiling(tmp_path):
    cfgs = _configs([("0", "2"), ("1", "abc")])
    with counting_traces(programs) as traces, pytest.raises(ConfigError) as error:
        sweep.run_sweep(cfgs, [tmp_path / "a", tmp_path / "b"])
    message = str(error.value)
    assert message.startswith("algo.e0='abc' must be a number") and "sweep point 1" in message
    assert "\n" not in message
    with pytest.raises(ConfigError, match=r"^env\.backend='nosuch' is not one of") as error:
        sweep.run_sweep(_configs([("0", "2")], "env.backend=nosuch"), [tmp_path / "c"])
    with pytest.raises(ConfigError, match=r"^sweep\.max_parallel=0 must be an integer >= 1"):
        sweep.run_sweep(_configs([("0", "2")]), [tmp_path / "d"], max_parallel=0)
    assert not traces and not list(tmp_path.iterdir())  # nothing traced, no folder written


@pytest.mark.parametrize(
    "overrides, start",
    [(["algo.nosuch=1,2"], "error: Could not override 'algo.nosuch'"),
     (["algo.e0=2,abc"], "error: algo.e0='abc' must be a number"),
     (["+sweep=default", "sweep.resume=yes", "seed=0,1"], "error: sweep.resume='yes' must be true or false")],
    ids=["unknown-key", "not-a-number", "resume-not-a-bool"],
)
def test_cli_bad_sweep_key_is_one_line(tmp_path, overrides, start):
    result = subprocess.run(
        [sys.executable, "-m", "susacer_jax.train", "-m", *TINY, *overrides, "hydra/launcher=vectorized",
         f"hydra.sweep.dir={tmp_path}"],
        cwd=REPO, capture_output=True, text=True, timeout=120,
    )
    lines = _stderr_lines(result)
    assert result.returncode == 2 and len(lines) == 1 and lines[0].startswith(start), result.stderr
    assert not list(tmp_path.glob("*/evaluations.csv")) and not list(tmp_path.glob("[0-9]*"))


def test_static_keys_split_a_sweep_into_programs(monkeypatch, tmp_path):
    cfgs = _configs([("0", "2"), ("1", "4")]) + _configs([("0", "2")], "num_envs=8") + _configs(
        [("0", "1")], "algo=acer")
    programs = sweep.plan_sweep(cfgs)  # no compilation
    assert [p.points for p in programs] == [(0, 1), (2,), (3,)]
    assert sweep.static_differences(cfgs, programs) == ["algo.name", "num_envs"]
    ran, logs = [], []
    monkeypatch.setattr(sweep, "_run_program", lambda program, *args: ran.append(program.points))
    sweep.run_sweep(cfgs, [tmp_path / str(i) for i in range(4)], log=logs.append)
    assert ran == [(0, 1), (2,), (3,)]
    assert logs[0].startswith("sweep | 4 points as 3 separate programs, one after another: they differ in "
                              "algo.name, num_envs (not vectorisable")


@pytest.mark.parametrize(
    "points, max_parallel, devices, layout",
    [(3, None, 1, (1, 3, 1)), (3, 2, 1, (2, 2, 1)), (9, 4, 1, (3, 3, 1)), (3, None, 2, (1, 4, 2)),
     (5, 2, 2, (3, 2, 2)), (1, None, 2, (1, 1, 1)), (4, 1, 2, (4, 1, 1))],
)
def test_piece_layout(points, max_parallel, devices, layout):
    assert programs.piece_layout(points, max_parallel, devices) == layout


@pytest.mark.slow  # a long system test: .ci/run runs it after the default test command
def test_cli_vectorized_launcher_shards_over_two_devices(swept, tmp_path):
    """The Hydra launcher end to end, on two forced CPU devices: 4 points, 2 per device."""
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    result = subprocess.run(
        [sys.executable, "-m", "susacer_jax.train", "-m", *TINY, "seed=0,1", "algo.e0=2,4",
         "hydra/launcher=vectorized", f"hydra.sweep.dir={tmp_path}"],
        cwd=REPO, capture_output=True, text=True, timeout=600, env=env,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert "sweep | 4 points as one vectorised program" in result.stdout
    assert "1 piece(s) of 4 points" in result.stdout and "sharded over 2 cpu device(s)" in result.stdout
    # Hydra's job folders (hydra.sweep.dir/hydra.sweep.subdir) with .hydra/, each a complete run folder.
    for job in range(4):
        assert (tmp_path / str(job) / ".hydra" / "overrides.yaml").is_file()
        assert (tmp_path / str(job) / "summary.json").is_file()
    rows = _read_csv(tmp_path / "sweep_summary.csv")
    assert [r["overrides"] for r in rows] == ["seed=0 algo.e0=2", "seed=0 algo.e0=4", "seed=1 algo.e0=2",
                                              "seed=1 algo.e0=4"]
    # The points this sweep shares with the in-process one give the same evaluations.
    for job, point in ((0, 0), (3, 1)):
        assert_same_run(tmp_path / str(job), swept["dirs"][point])


@pytest.mark.slow  # a long system test: .ci/run runs it after the default test command
def test_submitit_local_launcher_runs_two_jobs(swept, tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "susacer_jax.train", "-m", *TINY, "seed=0,1", "hydra/launcher=submitit_local",
         "hydra.launcher.timeout_min=10", f"hydra.sweep.dir={tmp_path}"],
        cwd=REPO, capture_output=True, text=True, timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert len(list((tmp_path / ".submitit").glob("*/*_result.pkl"))) == 2
    for job in (0, 1):
        assert json.loads((tmp_path / str(job) / "summary.json").read_text())["env_steps"] == 1200
    # Job 1 (seed 1, the default E_0 = 4) is the fixture's single run, in its own process.
    assert (tmp_path / "1" / "evaluations.csv").read_text() == (swept["single"] / "evaluations.csv").read_text()
    assert (tmp_path / "1" / "metrics.csv").read_text().count("\n") == 4  # header + 3 chunks


def test_slurm_launcher_config_composes():
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        launcher = compose("config", overrides=["hydra/launcher=slurm"], return_hydra_config=True).hydra.launcher
    assert launcher._target_.endswith("SlurmLauncher")
    assert (launcher.gpus_per_node, launcher.timeout_min, launcher.max_num_timeout) == (1, 720, 0)


# Every file in susacer_jax/configs/sweep/, with the overrides its header's commands give (beside env=hopper).
SWEEP_FILES = {
    "default": [],
    "ablation": [],
    "tune_inputs": [],
    "tune_steps": [],
    "tune_schedule": [],
    "tune_network": [],
    "tune_discount": [],
    "tune_discount_ant": [],
    "tune_lr_schedule": [],
    "tune_budget": [],
    "tune_batch": [],
    "tune_widths": [],
    "tune_noise": [],
    "tune_window": [],
    "tune_layers": [],
    "tune_ppo": ["algo=ppo"],
    "tune_ppo_entropy": ["algo=ppo"],
    "schedules": ["algo.schedule=bandit"],
    "schedule_clock": [],
}


def test_every_sweep_file_is_checked():
    assert {path.stem for path in (Path(CONFIG_DIR) / "sweep").glob("*.yaml")} == set(SWEEP_FILES)


@pytest.mark.parametrize("name", sorted(SWEEP_FILES))
def test_a_sweep_file_composes_and_sweeps_real_keys(name):
    """A misspelt key in a sweep's grid (``algo.eo: 1,4``) would add a key that no run reads, so each swept key must
    exist in the composed config and every one of its values must give a config that plan_run accepts."""
    overrides = [f"+sweep={name}", "env=hopper", *SWEEP_FILES[name]]
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("config", overrides=overrides, return_hydra_config=True)
        grid = dict(cfg.hydra.sweeper.params or {})
        for key, values in grid.items():
            assert OmegaConf.select(cfg, key, default="absent") != "absent", f"{name}: {key} is no config key"
            for value in str(values).split(","):
                plan_run(compose("config", overrides=[*overrides, f"{key}={value}"]))
    if name != "default":
        assert "seed" in grid, f"{name} sweeps no seeds"
    if name not in ("default", "tune_ppo"):  # tune_ppo's points are each their own program (its header)
        # the seeds of a program vmapped as one, as the files' headers promise (not one process per point)
        assert cfg.hydra.launcher._target_.endswith("VectorizedLauncher"), f"{name} runs its points one by one"


# --- the ablation report


def _make_run(folder, *, e0, te, seed, returns, algo="susacer", steps=(0, 1_500_000, 3_000_000)):
    folder.mkdir(parents=True)
    schedule = f"  e0: {e0}\n  te: {te}\n" if e0 is not None else ""
    (folder / "config.yaml").write_text(
        f"env:\n  name: hopper\n  backend: pybullet\nalgo:\n  name: {algo}\n{schedule}seed: {seed}\n"
        f"total_timesteps: {steps[-1]}\n"
    )
    rows = "".join(f"{s},{r},1.0,1000\n" for s, r in zip(steps, returns, strict=True))
    (folder / "evaluations.csv").write_text("step,return_mean,return_std,episode_length_mean\n" + rows)
    (folder / "summary.json").write_text(json.dumps({"final_return": returns[-1]}))


# (E0, T_E) -> per seed the returns at 0, 1.5e6, 3e6. AULC = ((v0 + v1) / 2 + (v1 + v2) / 2) / 2.
ABLATION = {
    (2, 30000): [[0, 1000, 2000], [0, 1400, 2400]],  # finals 2000, 2400 -> 2200 ± 200; AULC 1000, 1300
    (2, 100000): [[0, 2000, 2000], [0, 2000, 3000]],  # finals 2000, 3000 -> 2500 ± 500; AULC 1500, 1750
    (4, 30000): [[0, 500, 1000], [0, 700, 1000], [0, 900, 1600]],  # 1200 ± 282.8; AULC 500, 600, 850
    (4, 100000): [[100, 300, 500]],  # one seed: 500 ± 0; AULC (200 + 400) / 2 = 300
}


def test_ablation_table_numbers_heat_map_and_paper(tmp_path, capsys):
    for (e0, te), seeds in ABLATION.items():
        for seed, returns in enumerate(seeds):
            _make_run(tmp_path / "runs" / f"{e0}_{te}_{seed}", e0=e0, te=te, seed=seed, returns=returns)
    _make_run(tmp_path / "runs" / "acer", e0=None, te=None, seed=0, returns=[0, 1, 2], algo="acer")
    out = tmp_path / "out"
    assert report.main(["--ablation", str(tmp_path / "runs"), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "leaving out runs of acer" in captured.err
    rows = {(int(r["e0"]), int(r["te"])): r for r in _read_csv(out / "ablation.csv")}
    assert set(rows) == set(ABLATION)

    def numbers(row, *columns):
        return [float(row[c]) for c in columns]

    stats = ("runs", "final_mean", "final_std", "aulc_mean", "aulc_std")
    assert numbers(rows[2, 30000], *stats) == [2, 2200, 200, 1150, 150]
    assert numbers(rows[2, 100000], *stats) == [2, 2500, 500, 1625, 125]
    assert numbers(rows[4, 30000], *stats) == pytest.approx(
        [3, 1200, np.std([1000, 1000, 1600]), 650, np.std([500, 600, 850])])
    assert numbers(rows[4, 100000], *stats) == [1, 500, 0, 300, 0]
    paper = ("paper_final_mean", "paper_final_std", "paper_aulc_mean", "paper_aulc_std")
    # susacer_jax/reference/paper_results.csv, ablation rows of HopperBulletEnv-v0
    assert numbers(rows[2, 30000], *paper) == [2218, 315, 2268, 126]
    assert numbers(rows[2, 100000], *paper) == [2486, 236, 2278, 133]
    assert numbers(rows[4, 30000], *paper) == [2457, 108, 2287, 65]
    assert numbers(rows[4, 100000], *paper) == [2551, 133, 2273, 108]

    md = (out / "ablation.md").read_text()
    assert "| E0 \\ T_E | 30000 | 100000 |" in md
    assert "| 2 | 2200 ± 200 (2218 ± 315) | 2500 ± 500 (2486 ± 236) |" in md  # final result grid
    assert "| 4 | 1200 ± 283 (2457 ± 108) | 500 ± 0 (2551 ± 133) |" in md
    assert "| 2 | 1150 ± 150 (2268 ± 126) | 1625 ± 125 (2278 ± 133) |" in md  # AULC grid
    assert md in captured.out

    from matplotlib import image

    png = out / "ablation_hopper.png"
    assert png.read_bytes()[:8] == PNG_MAGIC
    pixels = image.imread(png)
    assert pixels.shape[0] >= 300 and pixels.std() > 0.01


def test_ablation_of_no_susacer_runs_is_an_error(tmp_path, capsys):
    _make_run(tmp_path / "acer", e0=None, te=None, seed=0, returns=[0, 1, 2], algo="acer")
    assert report.main(["--ablation", str(tmp_path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "no SusACER runs" in err and err.strip().splitlines()[-1].startswith("report: error:")
