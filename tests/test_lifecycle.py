"""A run's lifecycle: checkpoints, resume (also after SIGKILL), damaged checkpoints, divergence, disk errors,
TensorBoard and progress output, and the evaluate and render commands."""

import base64
import csv
import io
import json
import os
import random
import re
import shutil
import signal
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
from conftest import TINY, compose_config, small_tmpfs

from susacer_jax.config import ConfigError
from susacer_jax.run import checkpoint
from susacer_jax.run import loop as train_module
from susacer_jax.run.logger import RunLogger, sweep_line
from susacer_jax.run.policy import evaluate_run
from susacer_jax.run.viewer import render_run

REPO = Path(__file__).resolve().parents[1]
QUIET = lambda *_: None  # noqa: E731


def _rows(path: Path) -> list[dict]:
    with open(path) as f:
        return list(csv.DictReader(f))


def _resume(run_dir: Path, *overrides: str, log=QUIET) -> dict:
    """Resume in this process exactly as ``python -m susacer_jax.train resume=RUN_DIR overrides...`` does."""
    task = [f"resume={run_dir}", *overrides]
    cfg = checkpoint.resume_config(run_dir, task, compose_config(*TINY, *task))
    return train_module.train(cfg, run_dir, log=log)


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory) -> Path:
    """An uninterrupted TINY run (1200 steps, evaluations at 0, 400, 800, 1200, checkpoints at 400, 800, 1200)."""
    run_dir = tmp_path_factory.mktemp("reference") / "run"
    train_module.train(compose_config(*TINY), run_dir, log=QUIET)
    return run_dir


def test_checkpoints_are_written_at_every_evaluation_and_validated(reference_run):
    steps = [s for s, _ in checkpoint.checkpoint_steps(reference_run)]
    assert steps == [1200, 800, 400]  # keep=3; the end of the run is one of them
    latest = checkpoint.validate(checkpoint.step_path(reference_run, 1200))
    assert latest.step == 1200 and latest.loop["chunk"] == 3 and latest.replay
    # The host loop state holds the rows written so far, so a resumed run rewrites the same CSV files.
    assert [r["step"] for r in latest.loop["evaluations"]] == [0, 400, 800, 1200]
    assert [float(r["return_mean"]) for r in _rows(reference_run / "evaluations.csv")] == [
        r["return_mean"] for r in latest.loop["evaluations"]]
    assert not list((reference_run / "checkpoints").glob(f"*{checkpoint.ORBAX_TMP}*"))


def test_resume_extends_a_finished_run_to_the_same_evaluations(reference_run, tmp_path):
    run_dir = tmp_path / "run"
    train_module.train(compose_config(*TINY, "total_timesteps=800", "checkpoint.keep=2"), run_dir, log=QUIET)
    assert len(_rows(run_dir / "evaluations.csv")) == 3
    messages = []
    summary = _resume(run_dir, "total_timesteps=1200", log=messages.append)
    assert any("resuming" in m and "step 800" in m for m in messages)
    assert (run_dir / "evaluations.csv").read_text() == (reference_run / "evaluations.csv").read_text()
    reference_summary = json.loads((reference_run / "summary.json").read_text())
    assert summary["updates"] == reference_summary["updates"] and summary["env_steps"] == 1200
    # Training metrics agree too (all but the wall-clock columns).
    timing = {"wall_s", "train_s"}
    for ours, theirs in zip(_rows(run_dir / "metrics.csv"), _rows(reference_run / "metrics.csv"), strict=True):
        assert {k: v for k, v in ours.items() if k not in timing} == {k: v for k, v in theirs.items()
                                                                      if k not in timing}
    assert [s for s, _ in checkpoint.checkpoint_steps(run_dir)] == [1200, 800]  # checkpoint.keep=2
    # Resuming a finished run without a longer budget trains nothing and says so.
    messages.clear()
    _resume(run_dir, log=messages.append)
    assert any("nothing to train" in m for m in messages)
    assert (run_dir / "evaluations.csv").read_text() == (reference_run / "evaluations.csv").read_text()


def test_resume_allows_only_budget_logger_and_checkpoint_overrides(reference_run, tmp_path):
    with pytest.raises(ConfigError) as error:
        checkpoint.resume_config(reference_run, [f"resume={reference_run}", "algo.n=3"], compose_config(*TINY))
    assert "algo.n=3" in str(error.value) and "\n" not in str(error.value)
    with pytest.raises(ConfigError, match="not a run folder"):
        checkpoint.resume_config(tmp_path, [f"resume={tmp_path}"], compose_config(*TINY))
    task = [f"resume={reference_run}", "total_timesteps=5000", "checkpoint.keep=1"]
    cfg = checkpoint.resume_config(reference_run, task, compose_config(*TINY, "seed=7", *task))
    assert cfg.total_timesteps == 5000 and cfg.checkpoint.keep == 1
    assert cfg.seed == 0  # the run's own config, not the composed one


# A tiny run on a host simulator (PyBullet hopper, 2 envs): its episodes restart at every evaluation boundary. The
# step sizes stay constant (hopper's tuned file decays them over total_timesteps, and a run planned for 400 steps
# then extended is, by design, not the run planned for 1200: docs/algorithm.md).
HOST_TINY = [*TINY, "env=hopper", "env.backend=pybullet", "num_envs=2", "env.episode_length=60", "eval.episodes=1",
             "algo.lr_schedule=constant"]


def test_a_host_simulator_run_resumes_to_the_same_evaluations(tmp_path):
    """A PyBullet run's simulator state lives outside the checkpoint; its episodes restart at each evaluation
    boundary, each env's newest stored step closed, so a resumed run equals the uninterrupted one."""
    uninterrupted, resumed = tmp_path / "uninterrupted", tmp_path / "resumed"
    train_module.train(compose_config(*HOST_TINY), uninterrupted, log=QUIET)
    train_module.train(compose_config(*HOST_TINY, "total_timesteps=400"), resumed, log=QUIET)
    task = [f"resume={resumed}", "total_timesteps=1200"]
    cfg = checkpoint.resume_config(resumed, task, compose_config(*HOST_TINY, *task))
    train_module.train(cfg, resumed, log=QUIET)
    assert (resumed / "evaluations.csv").read_text() == (uninterrupted / "evaluations.csv").read_text()
    timing = {"wall_s", "train_s"}
    for ours, theirs in zip(_rows(resumed / "metrics.csv"), _rows(uninterrupted / "metrics.csv"), strict=True):
        assert {k: v for k, v in ours.items() if k not in timing} == {k: v for k, v in theirs.items()
                                                                      if k not in timing}


@pytest.mark.slow  # a long system test: .ci/run runs it after the default test command
def test_sigkill_at_a_random_moment_then_resume_gives_the_same_evaluations(tmp_path):
    overrides = [*TINY, "total_timesteps=2800"]  # 7 evaluation intervals
    run_dir = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "susacer_jax.train", *overrides, f"hydra.run.dir={run_dir}"],
        cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )
    try:
        deadline = time.monotonic() + 300
        while not checkpoint.checkpoint_steps(run_dir) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        time.sleep(random.Random(6).uniform(0.0, 1.5))  # somewhere in the training loop (chunk, eval or save)
        assert proc.poll() is None, "the run ended before it was killed: " + proc.stderr.read()[-2000:]
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    evaluated = [int(r["step"]) for r in _rows(run_dir / "evaluations.csv")]

    resumed = subprocess.run([sys.executable, "-m", "susacer_jax.train", f"resume={run_dir}"], cwd=REPO,
                             capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    match = re.search(r"resuming .* \(step (\d+),", resumed.stdout)
    assert match, resumed.stdout
    assert int(match.group(1)) >= evaluated[-1] - 400  # at most one evaluation interval of work lost

    # The reference runs through the CLI as well: the CLI splits a run over one CPU device per core, and a split run
    # draws its minibatches per device (off_policy.minibatch_gradients), so it repeats exactly only for the same
    # device count (this test process has one device).
    uninterrupted = tmp_path / "uninterrupted"
    command = [sys.executable, "-m", "susacer_jax.train", *overrides, f"hydra.run.dir={uninterrupted}"]
    reference = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert reference.returncode == 0, reference.stderr[-3000:]
    assert (run_dir / "evaluations.csv").read_text() == (uninterrupted / "evaluations.csv").read_text()


def test_damaged_checkpoints_are_skipped_with_a_message(reference_run, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(reference_run, run_dir)
    (run_dir / "summary.json").unlink()  # a run stopped after its last checkpoint: a resume has something to do
    # A truncated data file in the newest checkpoint (as a full disk or a copy cut short leaves it).
    newest = checkpoint.step_path(run_dir, 1200)
    data = max((p for p in newest.rglob("*") if p.is_file() and p.name != checkpoint.MANIFEST),
               key=lambda p: p.stat().st_size)
    data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])
    messages = []
    found = checkpoint.latest_valid(run_dir, messages.append)
    assert found.step == 800
    assert len(messages) == 1 and "skipping damaged checkpoint" in messages[0] and data.name in messages[0]
    # The resumed run redoes the last interval and ends where the uninterrupted one did.
    _resume(run_dir)
    assert (run_dir / "evaluations.csv").read_text() == (reference_run / "evaluations.csv").read_text()
    assert checkpoint.validate(newest).step == 1200

    # A same-size corruption is caught by the checksum, a missing manifest as an unfinished checkpoint.
    middle = checkpoint.step_path(run_dir, 800)
    data = max((p for p in middle.rglob("*") if p.is_file() and p.name != checkpoint.MANIFEST),
               key=lambda p: p.stat().st_size)
    raw = bytearray(data.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    data.write_bytes(bytes(raw))
    with pytest.raises(checkpoint.CheckpointError, match="checksum"):
        checkpoint.validate(middle)
    (checkpoint.step_path(run_dir, 400) / checkpoint.MANIFEST).unlink()
    with pytest.raises(checkpoint.CheckpointError, match="not finished"):
        checkpoint.validate(checkpoint.step_path(run_dir, 400))


def test_nan_stops_the_run_with_step_and_quantity_keeping_the_last_good_checkpoint(tmp_path):
    # No learning in the first interval, then an actor step size that overflows float32 within a few updates.
    cfg = compose_config(*TINY, "algo.learning_starts=400", "algo.actor_lr=1e38")
    run_dir = tmp_path / "run"
    with pytest.raises(train_module.TrainingDiverged) as error:
        train_module.train(cfg, run_dir, log=QUIET)
    message = str(error.value)
    assert message.startswith("training diverged at step 800: ") and "\n" not in message
    assert re.search(r"(a network parameter is NaN or infinite|[a-z_]+ = (nan|inf|-inf))", message), message
    assert "step_0000000400" in message
    assert [s for s, _ in checkpoint.checkpoint_steps(run_dir)] == [400]
    assert checkpoint.validate(checkpoint.step_path(run_dir, 400)).loop["chunk"] == 1
    assert [int(r["step"]) for r in _rows(run_dir / "evaluations.csv")] == [0, 400]


def test_unwritable_run_folder_is_one_clear_error(tmp_path):
    # (When Hydra itself cannot create hydra.run.dir, Hydra reports it before the trainer starts.)
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    with pytest.raises(OSError) as error:
        train_module.train(compose_config(*TINY), blocker / "run", log=QUIET)
    assert "Not a directory" in str(error.value) and "\n" not in str(error.value)


def test_full_disk_is_one_clear_error(tmp_path):
    # A real full disk: a 96 KiB tmpfs holds the run folder's files but not a checkpoint.
    with small_tmpfs(tmp_path / "small_disk", "96k") as mount_point:
        with pytest.raises(checkpoint.CheckpointError) as error:
            train_module.train(compose_config(*TINY), mount_point / "run", log=QUIET)
        message = str(error.value)  # python -m susacer_jax.train prints it as "error: <message>", exit code 2
        assert message.startswith("could not write checkpoint ") and "not enough free disk space" in message
        assert "\n" not in message
        assert not list((mount_point / "run" / "checkpoints").iterdir())  # nothing half-written is left
        assert [int(r["step"]) for r in _rows(mount_point / "run" / "evaluations.csv")] == [0, 400]


def _read_scalars(folder: Path) -> dict[str, list[tuple[int, float]]]:
    """TensorBoard event files -> {tag: [(step, value)]}, read as TFRecords with tensorboardX's protobufs."""
    from tensorboardX.proto import event_pb2

    scalars: dict[str, list] = {}
    for path in sorted(folder.glob("events.out.tfevents.*")):
        data = path.read_bytes()
        offset = 0
        while offset < len(data):
            (length,) = struct.unpack("<Q", data[offset : offset + 8])
            event = event_pb2.Event.FromString(data[offset + 12 : offset + 12 + length])
            offset += 12 + length + 4
            for value in event.summary.value:
                scalars.setdefault(value.tag, []).append((event.step, value.simple_value))
    return scalars


def test_tensorboard_scalars_beside_the_csv(reference_run):
    scalars = _read_scalars(reference_run / "tensorboard")
    evaluations = _rows(reference_run / "evaluations.csv")
    assert scalars["eval/return_mean"] == [(int(r["step"]), pytest.approx(float(r["return_mean"])))
                                           for r in evaluations]
    for tag in ("train/actor_loss", "train/critic_loss", "train/mean_weight", "train/truncated_fraction",
                "train/expected_hold", "train/p", "train/train_return_mean", "perf/env_steps_per_s"):
        assert [step for step, _ in scalars[tag]] == [400, 800, 1200], tag
    metrics = _rows(reference_run / "metrics.csv")
    assert [v for _, v in scalars["train/mean_weight"]] == pytest.approx([float(r["mean_weight"]) for r in metrics])


def test_tensorboard_events_rewritten_from_the_csv_files_are_the_ones_written_in_training(reference_run, tmp_path):
    """results/ keeps a run's CSV files, not its events: ``report --tensorboard`` writes them again, the same eval/
    and train/ scalars (to float32, as TensorBoard stores them), and leaves a folder that has events alone."""
    from susacer_jax import report

    copy = tmp_path / "run"
    shutil.copytree(reference_run, copy, ignore=shutil.ignore_patterns("tensorboard", "checkpoints"))
    assert report.main(["--tensorboard", str(tmp_path)]) == 0
    ours, theirs = _read_scalars(copy / "tensorboard"), _read_scalars(reference_run / "tensorboard")
    assert sorted(ours) == sorted(tag for tag in theirs if not tag.startswith("perf/"))
    for tag, values in ours.items():
        assert values == theirs[tag], tag
    before = sorted(p.name for p in (copy / "tensorboard").iterdir())
    assert report.main(["--tensorboard", str(tmp_path)]) == 0
    assert sorted(p.name for p in (copy / "tensorboard").iterdir()) == before


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_is_a_bar_on_a_terminal_and_plain_lines_otherwise(tmp_path):
    logger_cfg = {"progress": True, "tensorboard": False}
    evaluation = {"step": 400, "return_mean": 12.5, "return_std": 1.0, "episode_length_mean": 12.0}
    metrics = {"step": 400, "expected_hold": 1.5}
    lines = []
    plain = RunLogger(logger_cfg, tmp_path, total_steps=1200, log=lines.append, stream=io.StringIO())
    plain.evaluation(400, evaluation, metrics, steps_per_s=1000.0, eta_s=0.8, updates=100)
    plain.close()
    assert len(lines) == 1 and lines[0].startswith("step       400/1200 |") and "eval     12.50 ± 1.00" in lines[0]
    terminal = _Terminal()
    bar = RunLogger(logger_cfg, tmp_path, total_steps=1200, log=lines.append, stream=terminal)
    bar.evaluation(400, evaluation, metrics, steps_per_s=1000.0, eta_s=0.8, updates=100)
    bar.close()
    assert len(lines) == 1  # the bar replaced the plain lines
    assert "400/1200" in terminal.getvalue() and "eval 12.50" in terminal.getvalue()


def test_a_sweeps_line_gives_the_points_mean_return_its_range_and_mean_forward_velocity():
    rows = [{"return_mean": 100.0, "env_x_velocity": 1.0}, {"return_mean": 400.0, "env_x_velocity": 2.5},
            {"return_mean": 250.0, "env_x_velocity": -0.5}]
    line = sweep_line(30000, 90000, 3000.0, 20.0, rows)
    assert line == ("step     30000/90000 |     3000 steps/s over 3 points | ETA 0:00:20 | eval mean    250.00 "
                    "(min 100.00, max 400.00, x vel 1.00)")
    # a velocity that not every point's row has (another env) is left out rather than averaged over some points
    assert sweep_line(30000, 90000, 3000.0, 20.0, [rows[0], {"return_mean": 50.0}]).endswith("max 100.00)")


def test_evaluate_reproduces_the_runs_last_evaluation(reference_run):
    last = _rows(reference_run / "evaluations.csv")[-1]
    result = evaluate_run(reference_run, log=QUIET)
    assert result["checkpoint_step"] == int(last["step"]) == 1200
    for field in ("return_mean", "return_std", "return_min", "return_max", "episode_length_mean"):
        assert result[field] == float(last[field]), field
    written = reference_run / "evaluate" / "step_1200-generalized-seed0-2ep.json"
    assert json.loads(written.read_text())["returns"] == result["returns"]
    # A named checkpoint, more episodes, another Brax backend of the same env (the command line).
    from susacer_jax.evaluate import main

    flags = ["--episodes", "3", "--checkpoint", "800", "--backend", "spring", "--seed", "1"]
    assert main([str(reference_run), *flags]) == 0
    other = json.loads((reference_run / "evaluate" / "step_800-spring-seed1-3ep.json").read_text())
    assert other["episodes"] == 3 and len(other["returns"]) == 3 and other["backend"] == "spring"
    with pytest.raises(SystemExit) as exit_code:  # argparse: one error line naming the flag
        main([str(reference_run), "--episodes", "0"])
    assert exit_code.value.code == 2


def test_render_writes_an_html_viewer_with_the_episodes_frames(reference_run, tmp_path):
    from susacer_jax.run.policy import load_policy
    from susacer_jax.run.viewer import episode_states

    out = render_run(reference_run, out=tmp_path / "episode.html", log=QUIET)
    page = out.read_text()
    assert page.startswith("<!DOCTYPE html>") and "brax-viewer" in page
    system = json.loads(zlib.decompress(base64.b64decode(re.search(r'var system = "([^"]*)"', page).group(1))))
    # The same episode, stepped again: the page holds one frame per step plus the start, body by body.
    states, _ = episode_states(load_policy(reference_run, num_envs=1, log=QUIET), seed=0)
    frames = system["states"]["x"]
    assert len(frames) == len(states) >= 2
    for frame, state in zip(frames, states, strict=True):
        np.testing.assert_allclose(np.array(frame["pos"]), np.asarray(state.x.pos), rtol=1e-6, atol=1e-7)


def test_render_refuses_host_backends_with_one_line(reference_run):
    from susacer_jax.render import main

    assert main([str(reference_run), "--backend", "pybullet"]) == 2


def test_analysis_notebook_executes_on_a_run(reference_run, tmp_path, monkeypatch):
    import nbformat
    from nbclient import NotebookClient

    notebook = nbformat.read(REPO / "notebooks" / "analysis.ipynb", as_version=4)
    report_dir = tmp_path / "report"
    monkeypatch.setenv("SUSACER_RUNS", str(reference_run))
    monkeypatch.setenv("SUSACER_REPORT", str(report_dir))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    monkeypatch.delenv("MPLBACKEND", raising=False)  # the kernel's inline backend puts figures in the outputs
    NotebookClient(notebook, timeout=300, kernel_name="python3",
                   resources={"metadata": {"path": str(REPO / "notebooks")}}).execute()
    outputs = [o for cell in notebook.cells if cell.cell_type == "code" for o in cell.get("outputs", [])]
    assert not [o for o in outputs if o.output_type == "error"]
    assert any("last at step 1200" in o.get("text", "") for o in outputs)
    assert sum("image/png" in o.get("data", {}) for o in outputs) >= 3  # two figures and the report's curves
    assert (report_dir / "results.md").is_file() and (report_dir / "results.csv").is_file()
