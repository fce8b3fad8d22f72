"""Campaigns (susacer_jax/campaign.py): checked before any run, finished runs skipped, a SIGKILLed campaign continued
to the same evaluations as an uninterrupted one, and --status telling each point's state."""

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from susacer_jax import campaign as campaign_lib
from susacer_jax.config import ConfigError
from susacer_jax.run import checkpoint

REPO = Path(__file__).resolve().parents[1]
QUIET = lambda *_: None  # noqa: E731

# PyBullet hopper at the paper's protocol, made tiny: 1200 env steps, an evaluation every 400.
TINY_OVERRIDES = ["eval.interval=400", "eval.episodes=1", "env.episode_length=60", "algo.learning_starts=200",
                  "algo.batch_size=16", "algo.buffer_size=4000", "algo.hidden_sizes=[16,16]"]


def _write(path: Path, root: Path, **grid) -> Path:
    spec = {"root": str(root), "workers": 1, "overrides": TINY_OVERRIDES,
            "grids": [{"experiments": ["paper_hopper"], "algos": ["susacer"], "seeds": [0, 1], "budget": 1200,
                       **grid}]}
    path.write_text(yaml.safe_dump(spec))
    return path


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> campaign_lib.Campaign:
    """A tiny campaign run to its end without interruption (two seeds)."""
    folder = tmp_path_factory.mktemp("campaign")
    campaign = campaign_lib.load(str(_write(folder / "tiny.yaml", folder / "results")))
    counts = campaign_lib.run(campaign, log=QUIET)
    assert counts == {"done_before": 0, "finished": 2, "stopped": 0, "failed": 0}
    return campaign


def test_a_finished_campaign_runs_nothing_again_and_keeps_no_checkpoint(finished):
    paths = [p.run_dir / "evaluations.csv" for p in finished.points]
    before = [(p.read_text(), p.stat().st_mtime_ns) for p in paths]
    assert [len(text.splitlines()) for text, _ in before] == [5, 5]  # a header, then steps 0, 400, 800, 1200
    counts = campaign_lib.run(finished, log=QUIET)
    assert counts == {"done_before": 2, "finished": 0, "stopped": 0, "failed": 0}
    assert [(p.read_text(), p.stat().st_mtime_ns) for p in paths] == before
    for point in finished.points:
        assert not checkpoint.checkpoint_steps(point.run_dir)  # a finished run keeps no checkpoint
        assert point.run_dir.parent.name == "hopper-susacer" and (point.run_dir / "train.log").is_file()
    text = campaign_lib.status_text(finished)
    assert text.count(" done ") == 2 and "2 of 2 points done" in text


def test_status_says_an_extended_run_without_its_checkpoint_trains_again_from_zero(finished, tmp_path):
    """A fresh clone holds a finished run's files but no checkpoint: a larger budget trains it again from step 0,
    and --status and its ETA say so rather than counting from the step it ended at."""
    spec = _write(tmp_path / "longer.yaml", finished.root, budget=1600)
    rows = campaign_lib.status_rows(campaign_lib.load(str(spec)))
    assert [row["state"] for row in rows] == ["ended at 1200, no checkpoint"] * 2
    assert [row["step"] for row in rows] == [0, 0]
    state = campaign_lib.point_state(finished.points[0])
    assert state.finished and state.checkpoint is None
    assert state.resumes_from(1200) == 1200 and state.resumes_from(1600) == 0
    with_checkpoint = campaign_lib.PointState(1200, True, False, None, checkpoint=1200)
    assert with_checkpoint.resumes_from(1600) == 1200


@pytest.mark.slow  # a long system test: .ci/run runs it after the default test command
def test_a_sigkilled_campaign_continues_to_the_same_evaluations(finished, tmp_path):
    spec = _write(tmp_path / "tiny.yaml", tmp_path / "results")
    command = [sys.executable, "-m", "susacer_jax.campaign", str(spec)]
    proc = subprocess.Popen(command, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # its own process group: the kill reaches its train process too
    first = tmp_path / "results" / "hopper-susacer" / "seed0"
    try:
        deadline = time.monotonic() + 300
        while not checkpoint.checkpoint_steps(first) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        time.sleep(random.Random(3).uniform(0.0, 1.5))  # somewhere in the first run's training loop
        assert proc.poll() is None, "the campaign ended before it was killed: " + proc.stderr.read()[-2000:]
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    killed = campaign_lib.load(str(spec))
    states = [row["state"] for row in campaign_lib.status_rows(killed)]
    assert states[0].startswith("partial at step ") and states[1] == "not started", states
    status = subprocess.run([*command, "--status"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert status.returncode == 0 and "partial at step" in status.stdout and "not started" in status.stdout

    counts = campaign_lib.run(killed, log=QUIET)
    assert counts == {"done_before": 0, "finished": 2, "stopped": 0, "failed": 0}
    assert "resuming" in (first / "train.log").read_text()
    for ours, theirs in zip(killed.points, finished.points, strict=True):
        assert (ours.run_dir / "evaluations.csv").read_text() == (theirs.run_dir / "evaluations.csv").read_text()


def test_stop_after_stops_at_a_checkpoint_and_the_next_call_continues(finished, tmp_path):
    """A deadline already passed: each run stops at its first checkpoint; calling again finishes the same runs."""
    spec = _write(tmp_path / "tiny.yaml", tmp_path / "results", seeds=[0])
    campaign = campaign_lib.load(str(spec), stop_after="1s")
    counts = campaign_lib.run(campaign, log=QUIET)
    assert counts["stopped"] == 1 and counts["finished"] == 0
    assert [row["state"] for row in campaign_lib.status_rows(campaign)] == ["partial at step 400"]
    assert campaign_lib.run(campaign_lib.load(str(spec)), log=QUIET)["finished"] == 1
    ours = campaign.points[0].run_dir / "evaluations.csv"
    assert ours.read_text() == (finished.points[0].run_dir / "evaluations.csv").read_text()


def test_finish_runs_lets_the_running_run_reach_its_target_and_starts_no_other(finished, tmp_path):
    """A deadline passed during the first run: with finish_runs it trains to its end; the second seed never starts."""
    spec = _write(tmp_path / "tiny.yaml", tmp_path / "results")
    campaign = campaign_lib.load(str(spec), stop_after="1s", finish_runs=True)
    counts = campaign_lib.run(campaign, log=QUIET)
    assert counts == {"done_before": 0, "finished": 1, "stopped": 0, "failed": 0}
    assert [row["state"] for row in campaign_lib.status_rows(campaign)] == ["done", "not started"]
    ours = campaign.points[0].run_dir / "evaluations.csv"
    assert ours.read_text() == (finished.points[0].run_dir / "evaluations.csv").read_text()


@pytest.mark.parametrize(
    ("grid", "message"),
    [
        ({"experiments": ["paper_nothing"]}, r"^campaign\.grids\[0\]\.experiments: 'paper_nothing' is not one of: "),
        ({"algos": ["dqn"]}, r"^campaign\.grids\[0\]\.algos: 'dqn' is not one of: "),
        ({"seeds": []}, r"^campaign\.grids\[0\]\.seeds=\[\] must be a non-empty list of integers"),
        ({"budget": 300}, r"^campaign\.grids\[0\]\.budget=300 is below one evaluation interval \(eval\.interval=400\)"),
        ({"budget": -5}, r"^campaign\.grids\[0\]\.budget=-5 must be a positive integer"),
        ({"colour": 1}, r"^campaign\.grids\[0\]\.colour is not a grid key"),
    ],
)
def test_bad_campaign_input_is_one_line_naming_the_field_before_any_run(tmp_path, grid, message):
    spec = _write(tmp_path / "bad.yaml", tmp_path / "results", **grid)
    with pytest.raises(ConfigError, match=message) as error:
        campaign_lib.load(str(spec))
    assert "\n" not in str(error.value)
    assert not (tmp_path / "results").exists()
    result = subprocess.run([sys.executable, "-m", "susacer_jax.campaign", str(spec)], cwd=REPO,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and result.stderr.startswith("error: campaign.")
    assert not (tmp_path / "results").exists()


def test_campaign_level_values_are_checked(tmp_path):
    spec = _write(tmp_path / "bad.yaml", tmp_path / "results")
    with pytest.raises(ConfigError, match=r"^campaign\.workers=0 must be an integer >= 1"):
        campaign_lib.load(str(spec), workers=0)
    with pytest.raises(ConfigError, match=r"^campaign\.finish_runs='yes' must be true or false"):
        campaign_lib.load(str(spec), finish_runs="yes")
    with pytest.raises(ConfigError, match=r"^campaign\.stop_after='soon' must be a positive duration"):
        campaign_lib.load(str(spec), stop_after="soon")
    with pytest.raises(ConfigError, match=r"^campaign 'no_such_campaign' is not a file nor one of: .*paper_reduced"):
        campaign_lib.load("no_such_campaign")


def test_grid_keeps_only_the_named_grids_and_their_budgets(tmp_path):
    spec = yaml.safe_load(_write(tmp_path / "two.yaml", tmp_path / "results").read_text())
    first = spec["grids"][0]
    spec["grids"] += [{**first, "seeds": [2]}, {**first, "budget": 2400}]  # 2: a new seed; 3: extends seeds 0-1
    path = tmp_path / "three.yaml"
    path.write_text(yaml.safe_dump(spec))
    every = campaign_lib.load(str(path))
    assert [(j.point.name, j.target) for j in every.jobs] == [
        ("hopper-susacer/seed0", 1200), ("hopper-susacer/seed1", 1200), ("hopper-susacer/seed2", 1200),
        ("hopper-susacer/seed0", 2400), ("hopper-susacer/seed1", 2400)]
    first_two = campaign_lib.load(str(path), grids=[1, 2])
    assert [(j.point.name, j.target) for j in first_two.jobs] == [
        ("hopper-susacer/seed0", 1200), ("hopper-susacer/seed1", 1200), ("hopper-susacer/seed2", 1200)]
    assert {p.name: p.budget for p in first_two.points} == {
        "hopper-susacer/seed0": 1200, "hopper-susacer/seed1": 1200, "hopper-susacer/seed2": 1200}
    third = campaign_lib.load(str(path), grids=[3])
    assert [(j.point.name, j.target) for j in third.jobs] == [("hopper-susacer/seed0", 2400),
                                                              ("hopper-susacer/seed1", 2400)]
    for bad in ([4], [0], [1, 1], []):
        with pytest.raises(ConfigError, match=r"^campaign --grid .* must name each grid once, by its number in the "
                                              r"file: 1 to 3$"):
            campaign_lib.load(str(path), grids=bad)


def test_the_paper_campaign_declares_its_grids_in_order_of_priority():
    campaign = campaign_lib.load("paper_reduced", compose=campaign_lib.compose_config)
    first = campaign.jobs[:4]
    assert [(j.point.name, j.target) for j in first] == [
        ("hopper-susacer/seed0", 100000), ("hopper-acer/seed0", 100000),
        ("hopper-susacer/seed1", 100000), ("hopper-acer/seed1", 100000)]
    assert len(campaign.points) == 30 and len(campaign.jobs) == 42  # 24 + 12 extensions to 3e5 + 6 SAC/PPO
    budgets = {p.name: p.budget for p in campaign.points}
    assert budgets["halfcheetah-acer/seed2"] == 300000 and budgets["ant-susacer/seed0"] == 100000
    assert all(p.eval_interval == 10000 for p in campaign.points)


def test_slots_deal_the_cores_out_evenly(monkeypatch):
    monkeypatch.setattr(os, "sched_getaffinity", lambda _: {0, 1, 2, 3})
    assert campaign_lib.slot_cores(2) == [[0, 1], [2, 3]]
    assert campaign_lib.slot_cores(1) == [[0, 1, 2, 3]]
    assert campaign_lib.slot_cores(3) == [[0], [1], [2, 3]]
    assert campaign_lib.slot_cores(5) == [[0], [1], [2], [3], [0]]


def test_slurm_submission_chains_a_points_jobs(finished, tmp_path):
    """--launcher slurm hands each job to submitit (here its debug executor, which runs a job in this process
    when its result is asked for): a point's extension is submitted after its shorter run and resumes it."""
    spec = tmp_path / "tiny.yaml"
    spec.write_text(yaml.safe_dump({
        "root": str(tmp_path / "results"), "workers": 1, "overrides": TINY_OVERRIDES,
        "grids": [{"experiments": ["paper_hopper"], "algos": ["susacer"], "seeds": [0], "budget": 800},
                  {"experiments": ["paper_hopper"], "algos": ["susacer"], "seeds": [0], "budget": 1200}]}))
    campaign = campaign_lib.load(str(spec))
    jobs = campaign_lib.submit_slurm(campaign, {"timeout_min": 10}, log=QUIET, cluster="debug")
    assert len(jobs) == 2
    for job in jobs:  # in order: the extension resumes the run its first job wrote
        assert job.result().returncode == 0
    point = campaign.points[0]
    assert campaign_lib.point_state(point).finished and campaign_lib.point_state(point).step == 1200
    assert (point.run_dir / "evaluations.csv").read_text() == (finished.points[0].run_dir /
                                                               "evaluations.csv").read_text()
    assert campaign_lib.submit_slurm(campaign, {}, log=QUIET, cluster="debug") == []  # nothing left to submit


def test_the_eta_assumes_a_settings_finished_rate_over_a_running_runs_early_one():
    """A run's first chunks may fill its replay buffer without updating: its rate so far is no guide to the rest,
    while the finished runs of its setting measured a whole run."""
    def row(setting, state, rate):
        return {"setting": setting, "state": state, "steps_per_s": rate}

    rows = [row("slow", "done", 140.0), row("slow", "done", 160.0), row("slow", "running, at step 100", 1100.0),
            row("slow", "not started", None), row("fast", "running, at step 100", 700.0),
            row("other", "not started", None)]
    mean = (140 + 160 + 1100 + 700) / 4
    assert campaign_lib.eta_rates(rows) == [150.0, 150.0, 150.0, 150.0, 700.0, mean]
    assert campaign_lib.eta_rates([row("a", "not started", None)]) == [None]


def _metrics(run_dir: Path, rows: list[tuple[int, float, float]]) -> None:
    run_dir.mkdir(parents=True, exist_ok=True)
    lines = ["step,train_return_mean,wall_s,train_s"] + [f"{s},0.0,{w},{t}" for s, w, t in rows]
    (run_dir / "metrics.csv").write_text("\n".join(lines) + "\n")


def test_a_resumed_runs_rate_leaves_out_every_sittings_start_up(tmp_path):
    """Six intervals of 1000 env steps, each 1.0 s of training and 0.1 s of evaluation and checkpoint; the first
    interval of each of two sittings also holds 20 s of start-up and compilation. Rate: 6000 / 6.6 s, as for a run
    that was never interrupted (the first sitting's start-up alone used to be left out: 5000 / 25.5 s = 196)."""
    wall = train = 0.0
    rows = []
    for interval in range(6):
        start_up = 20.0 if interval in (0, 3) else 0.0  # the second sitting resumed after interval 3
        train += 1.0
        wall += 1.1 + start_up
        rows.append(((interval + 1) * 1000, round(wall, 4), round(train, 4)))
    _metrics(tmp_path / "resumed", rows)
    assert campaign_lib._rate(tmp_path / "resumed") == pytest.approx(6000 / 6.6)
    _metrics(tmp_path / "once", [(1000, 21.1, 1.0), (2000, 22.2, 2.0), (3000, 23.3, 3.0)])
    assert campaign_lib._rate(tmp_path / "once") == pytest.approx(3000 / 3.3)


def test_a_campaign_checkpoint_root_is_checked(tmp_path):
    spec = yaml.safe_load(_write(tmp_path / "c.yaml", tmp_path / "results").read_text())
    spec["checkpoint_root"] = ""
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(spec))
    with pytest.raises(ConfigError, match=r"^campaign\.checkpoint_root='' must be a folder path"):
        campaign_lib.load(str(tmp_path / "c.yaml"))


@pytest.mark.slow  # a long system test: .ci/run runs it after the default test command
def test_a_run_continues_between_sittings_from_checkpoints_outside_the_work_tree_and_extends(finished, tmp_path):
    """Checkpoints in the campaign's checkpoint_root, outside the results tree. Sitting 1 stops at the first
    checkpoint; then the work tree is laid anew (the partial run folder is gone); sitting 2 rebuilds the folder from
    the checkpoint and finishes to the evaluations of an uninterrupted run, keeping its final checkpoint; a later
    grid extends it from that checkpoint (not from step 0) to the evaluations of an uninterrupted longer run."""
    import shutil

    root, kept = tmp_path / "work" / "results", tmp_path / "kept"

    def spec(*budgets: int) -> Path:
        text = yaml.safe_load(_write(tmp_path / "c.yaml", root, seeds=[0]).read_text())
        text.update(keep_checkpoints=True, checkpoint_root=str(kept))
        text["grids"] = [{**text["grids"][0], "budget": b} for b in budgets]
        (tmp_path / "c.yaml").write_text(yaml.safe_dump(text))
        return tmp_path / "c.yaml"

    first = campaign_lib.load(str(spec(1200)), stop_after="1s")
    assert campaign_lib.run(first, log=QUIET)["stopped"] == 1
    point = first.points[0]
    assert point.checkpoint_dir == kept / "hopper-susacer" / "seed0"
    assert [s for s, _ in checkpoint.checkpoint_steps(point.run_dir)] == [400]
    assert not (point.run_dir / "checkpoints").exists()  # nothing of it in the run folder
    shutil.rmtree(tmp_path / "work")  # a new work tree: the partial run was never committed

    assert [r["state"] for r in campaign_lib.status_rows(campaign_lib.load(str(spec(1200))))] == [
        "partial at step 400"]
    said = []
    assert campaign_lib.run(campaign_lib.load(str(spec(1200))), log=said.append)["finished"] == 1
    assert any(line.startswith(f"{point.run_dir}: run folder rebuilt from ") for line in said), said
    assert "resuming" in (point.run_dir / "train.log").read_text()
    ours = (point.run_dir / "evaluations.csv").read_text()
    assert ours == (finished.points[0].run_dir / "evaluations.csv").read_text()
    assert [s for s, _ in checkpoint.checkpoint_steps(point.run_dir)] == [1200]  # kept for the extension

    extended = campaign_lib.load(str(spec(1200, 1600)))
    assert campaign_lib.run(extended, log=QUIET)["finished"] == 1
    assert "step 1200" in (point.run_dir / "train.log").read_text().split("total_timesteps=1600")[-1]
    longer = tmp_path / "longer"
    done = subprocess.run([sys.executable, "-m", "susacer_jax.train", "experiment=paper_hopper", "algo=susacer",
                           "seed=0", "total_timesteps=1600", *TINY_OVERRIDES, "logger.progress=false",
                           f"hydra.run.dir={longer}"], cwd=REPO, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-2000:]
    assert (point.run_dir / "evaluations.csv").read_text() == (longer / "evaluations.csv").read_text()
