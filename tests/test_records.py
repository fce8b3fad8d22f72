"""A run's records stay true under bad input and full disks: the free-space check counts what a checkpoint writes,
a resume that would not train changes nothing, a misspelt key stops before anything exists, and a write that fails
names its file."""

import errno
import json
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

import jax.numpy as jnp
import pytest
from conftest import TINY, compose_config, small_tmpfs

from susacer_jax import files
from susacer_jax.core.replay import ReplayState, Transition, init_replay
from susacer_jax.run import checkpoint
from susacer_jax.run.logger import EventFile
from susacer_jax.run.loop import train
from susacer_jax.train import preflight

REPO = Path(__file__).resolve().parents[1]
QUIET = lambda *_: None  # noqa: E731
MIB = 1 << 20


class _State(NamedTuple):
    """A train state as a checkpoint sees it: parameters and a replay buffer (what ``written_bytes`` reads)."""

    params: jnp.ndarray
    replay: ReplayState


def _state(capacity: int, filled: int, obs: int = 26) -> _State:
    example = Transition(obs=jnp.zeros((1, obs)), action=jnp.zeros((1, 6)), reward=jnp.zeros(1),
                         terminated=jnp.zeros(1, bool), truncated=jnp.zeros(1, bool), next_obs=jnp.zeros((1, obs)),
                         new=jnp.zeros(1, bool), forced=jnp.zeros(1, bool), log_prob=jnp.zeros(1), p=jnp.zeros(1))
    replay = init_replay(capacity, example)
    replay = replay._replace(size=jnp.asarray(filled, jnp.int32), cursor=jnp.asarray(filled % capacity, jnp.int32))
    return _State(params=jnp.ones(1000), replay=replay)


def test_written_bytes_counts_the_filled_rows_of_the_replay_only():
    state = _state(capacity=1000, filled=250)
    row = sum(x.nbytes for x in _leaves(state.replay.data)) // 1000  # bytes of one stored step
    assert row == 4 * (26 + 6 + 1 + 26 + 1 + 1) + 4 * 1  # float32 fields and 4 one-byte flags
    # parameters (1000 float32) and cursor and size (int32 each) whole; the replay at 250 of 1000 rows
    assert checkpoint.written_bytes(state) == 4000 + 8 + 250 * row
    assert checkpoint.written_bytes(state._replace(replay=None)) == 4000
    assert checkpoint.written_bytes(_state(capacity=1000, filled=1000)) == 4000 + 8 + 1000 * row


def _leaves(tree):
    import jax

    return jax.tree.leaves(tree)


def test_a_checkpoint_that_fits_is_written_and_one_that_does_not_is_refused(tmp_path, monkeypatch):
    """A 200000-row buffer (47 MiB in memory) with 100 rows filled on a disk with 8 MiB free: written (the full
    in-memory size used to refuse it). The same buffer full does not fit and is refused before anything is written.
    What this isolates with a stand-in: the free space the check sees (shutil.disk_usage)."""
    real = checkpoint.shutil.disk_usage
    monkeypatch.setattr(checkpoint.shutil, "disk_usage", lambda path: real(path)._replace(free=8 * MIB))
    settings = checkpoint.CheckpointSettings(every=1, keep=3, replay=True)
    run_dir = tmp_path / "run"
    sparse = _state(capacity=200_000, filled=100)
    assert sum(x.nbytes for x in _leaves(sparse)) > 45 * MIB
    path = checkpoint.save(run_dir, 100, sparse, {"chunk": 1}, settings)
    assert checkpoint.validate(path).step == 100
    assert sum(f.stat().st_size for f in path.rglob("*") if f.is_file()) < 8 * MIB
    with pytest.raises(checkpoint.CheckpointError, match=r"not enough free disk space \(it needs about 4[0-9]\.\d "
                                                         r"MiB, 8\.0 MiB are free\)"):
        checkpoint.save(run_dir, 200, _state(capacity=200_000, filled=200_000), {"chunk": 2}, settings)
    assert [s for s, _ in checkpoint.checkpoint_steps(run_dir)] == [100]


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> Path:
    """A tiny Brax run trained to its budget (1200 env steps), with checkpoints."""
    run_dir = tmp_path_factory.mktemp("records") / "run"
    train(compose_config(*TINY), run_dir, log=QUIET)
    return run_dir


def _snapshot(folder: Path) -> dict:
    return {str(p.relative_to(folder)): (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(folder.rglob("*"))
            if p.is_file()}


@pytest.mark.parametrize("budget", [400, 1200])
def test_a_resume_that_would_not_train_changes_nothing_on_disk(finished_run, budget):
    """resume with total_timesteps at or below the run's steps: said, and nothing written (config.yaml kept its
    budget, summary.json its timings) from Python and from the command line, which exits 0 before compiling."""
    before = _snapshot(finished_run)
    messages = []
    cfg = checkpoint.resume_config(finished_run, [f"total_timesteps={budget}"],
                                   compose_config(*TINY, f"total_timesteps={budget}"))
    result = train(cfg, finished_run, log=messages.append)
    assert result == {"nothing_to_train": True, "env_steps": 1200}
    assert messages[0].startswith(f"nothing to train: {finished_run} has 1200 env steps")
    done = subprocess.run([sys.executable, "-m", "susacer_jax.train", f"resume={finished_run}",
                           f"total_timesteps={budget}"], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "nothing to train" in done.stdout and "compile" not in done.stdout
    assert _snapshot(finished_run) == before
    assert json.loads((finished_run / "summary.json").read_text())["env_steps"] == 1200


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["+algo.actor_lrr=1e-3"], "error: +algo.actor_lrr=1e-3: algo.actor_lrr is not a setting of any algorithm, "
                                   "env or run, so nothing would read it; did you mean algo.actor_lr? (set it "
                                   "without '+')"),
        (["++algo.critic_lrr=1e-3"], "did you mean algo.critic_lr?"),
        (["algo.actor_lrr=1e-3"], "error: Could not override 'algo.actor_lrr'. No config file defines "
                                  "algo.actor_lrr; did you mean algo.actor_lr?"),
        (["env=nothing"], "error: In 'config': Could not find 'env/nothing'"),
        (["algo.n=0"], "error: algo.n=0 must be >= 1"),
        (["-m", "seed=0,1", "+algo.nn=3"], "algo.nn is not a setting"),
    ],
)
def test_bad_input_is_one_line_and_exit_code_2_before_any_run_folder(tmp_path, capsys, overrides, message):
    run_dir = tmp_path / "run"
    assert preflight([*overrides, f"hydra.run.dir={run_dir}"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not run_dir.exists()


def test_good_input_and_sweeps_and_groups_pass_the_preflight(tmp_path):
    assert preflight(["env=hopper", "algo=acer", "++algo.actor_lr=1e-4", f"hydra.run.dir={tmp_path / 'r'}"]) is None
    assert preflight(["-m", "+sweep=ablation", "env=hopper", "hydra/launcher=vectorized"]) is None
    assert preflight(["--cfg", "job"]) is None  # Hydra's own flags are Hydra's to handle
    assert not (tmp_path / "r").exists()


def test_the_command_line_leaves_no_run_folder_for_a_config_error(tmp_path):
    run_dir = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "susacer_jax.train", "+algo.actor_lrr=1e-3",
                           f"hydra.run.dir={run_dir}"], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "did you mean algo.actor_lr" in done.stderr
    assert not run_dir.exists()


@pytest.fixture
def full_disk(tmp_path):
    """A real 128 KiB tmpfs (``conftest.small_tmpfs``): yields (mount point, a function that fills it up)."""
    with small_tmpfs(tmp_path / "disk", "128k") as mount_point:

        def fill() -> None:
            with open(mount_point / "filler", "ab", buffering=0) as f:
                try:
                    while True:
                        f.write(b"\0" * 4096)
                except OSError as error:
                    assert error.errno == errno.ENOSPC

        yield mount_point, fill


def test_a_csv_write_on_a_full_disk_names_the_file_and_keeps_the_old_one(full_disk):
    mount_point, fill = full_disk
    path = mount_point / "evaluations.csv"
    files.write_atomic(path, "step,return_mean\n0,1.0\n")
    fill()
    with pytest.raises(OSError) as error:
        files.write_atomic(path, "step,return_mean\n0,1.0\n" + "400,2.0\n" * 10000)
    assert error.value.errno == errno.ENOSPC and error.value.filename == str(path)
    assert str(path) in str(error.value) and "\n" not in str(error.value)
    assert path.read_text() == "step,return_mean\n0,1.0\n"
    assert sorted(p.name for p in mount_point.iterdir()) == ["evaluations.csv", "filler"]  # no temp file left


def test_a_tensorboard_write_on_a_full_disk_is_one_error_naming_the_events_file(full_disk, capfd):
    mount_point, fill = full_disk
    events = EventFile(mount_point / "tensorboard")
    events.add_scalar("eval/return_mean", 1.0, 0)
    events.flush()
    fill()
    with pytest.raises(OSError) as error:
        for step in range(1, 2000):  # more than the file's write buffer holds
            events.add_scalar("eval/return_mean", float(step), step)
        events.flush()
    assert error.value.errno == errno.ENOSPC and error.value.filename == str(events.path)
    assert events.path.parent == mount_point / "tensorboard" and events.path.name.startswith("events.out.tfevents.")
    with pytest.raises(OSError):
        events.close()
    captured = capfd.readouterr()
    assert "Traceback" not in captured.err + captured.out  # no writer thread printing its own
