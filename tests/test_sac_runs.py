"""SAC / SusSAC through the trainer: a sweep point equals the single run, the run folder, the host backend."""

import csv
import json

import pytest
from conftest import TINY, compose_config, counting_traces
from test_sweep import assert_same_run

from susacer_jax import sweep
from susacer_jax.run import programs
from susacer_jax.run.loop import train

POINTS = [("0", "1.0"), ("1", "0.5")]  # (seed, algo.reward_scale); the single run is POINTS[1]


def _configs(algo="sac"):
    return [compose_config(*TINY, f"algo={algo}", f"seed={seed}", f"algo.reward_scale={scale}")
            for seed, scale in POINTS]


def _read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def single(tmp_path_factory):
    """The single run of POINTS[1] (shared by the tests: each run costs a compilation)."""
    folder = tmp_path_factory.mktemp("sac") / "single"
    train(_configs()[1], folder, log=lambda *_: None)
    return folder


def test_sac_sweep_point_equals_the_single_run(single, tmp_path):
    dirs = [tmp_path / "grid" / str(i) for i in range(len(POINTS))]
    logs = []
    with counting_traces(programs) as traces:
        sweep.run_sweep(_configs(), dirs, log=logs.append)
    assert logs[0] == "sweep | 2 points as one vectorised program"
    assert traces == {"train_chunk": 1, "evaluate": 1}
    assert_same_run(dirs[1], single)
    with pytest.raises(AssertionError):  # the other point is another run
        assert_same_run(dirs[0], dirs[1])
    rows = _read_csv(tmp_path / "grid" / "sweep_summary.csv")
    assert [(r["algo"], r["seed"], float(r["algo.reward_scale"])) for r in rows] == [("sac", "0", 1.0),
                                                                                    ("sac", "1", 0.5)]
    assert "algo.alpha_lr" in rows[0] and "algo.b" not in rows[0]  # SAC's swept keys, not ACER's
    metrics = _read_csv(single / "metrics.csv")
    assert {"critic_loss", "actor_loss", "alpha", "entropy", "expected_hold"} <= set(metrics[0])
    summary = json.loads((single / "summary.json").read_text())
    assert summary["env_steps"] == 1200 and summary["updates"] == 251  # learning from 200 steps, 1 per vector step


def test_sussac_sustains_and_sac_never_does(single, tmp_path):
    """The behaviour policy's new-action fraction: ~1/E_t (plus forced starts) for sussac, exactly 1 for sac."""
    train(compose_config(*TINY, "algo=sussac", "algo.e0=4", "algo.te=1e9"), tmp_path, log=lambda *_: None)
    sussac = [float(r["new_action_fraction"]) for r in _read_csv(tmp_path / "metrics.csv")]
    assert [float(r["new_action_fraction"]) for r in _read_csv(single / "metrics.csv")] == [1.0, 1.0, 1.0]
    # E = 4 (p = 0.25), hold limit 4 (at least 1/4 new) and a forced new action at each of the ~10-40-step episodes'
    # starts: between 0.25 and ~0.5.
    assert all(0.25 < f < 0.55 for f in sussac), sussac
    assert [float(r["expected_hold"]) for r in _read_csv(tmp_path / "metrics.csv")] == pytest.approx([4.0] * 3)


def test_sac_trains_on_the_pybullet_host_backend(tmp_path):
    cfg = compose_config("env=hopper", "env.backend=pybullet", "algo=sac", "num_envs=1", "total_timesteps=300",
                         "eval.interval=150", "eval.episodes=1", "env.episode_length=50", "algo.learning_starts=100",
                         "algo.updates_per_step=1", "algo.batch_size=16", "algo.buffer_size=1000",
                         "algo.hidden_sizes=[16,16]", "logger.progress=false")
    summary = train(cfg, tmp_path, log=lambda *_: None)
    assert summary["env_steps"] == 300 and summary["updates"] == 201
    assert [int(r["step"]) for r in _read_csv(tmp_path / "evaluations.csv")] == [0, 150, 300]
