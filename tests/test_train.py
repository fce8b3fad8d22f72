"""The trainer end to end: config checks, the run folder, determinism, one compilation per run, the CLI."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from conftest import TINY, compose_config, counting_traces

from susacer_jax.config import ConfigError
from susacer_jax.run import loop as train_module
from susacer_jax.run import programs, records
from susacer_jax.run.plan import plan_run

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    "override, field",
    [
        ("algo.n=0", "algo.n"),
        ("algo.n=3000", "algo.n"),  # larger than buffer_size // num_envs = 1000
        ("algo.actor_lr=-1e-4", "algo.actor_lr"),
        ("algo.critic_lr=0", "algo.critic_lr"),
        ("algo.e0=0.5", "algo.e0"),
        ("algo.te=-1", "algo.te"),
        ("algo.batch_size=5000", "algo.batch_size"),  # more than the 200 steps stored when learning starts
        ("algo.learning_starts=4", "algo.learning_starts"),  # fewer than n steps per env
        ("algo.updates_per_step=0.3", "algo.updates_per_step"),  # 1.2 updates per vector step of 4
        ("algo.updates_per_step=0", "algo.updates_per_step"),
        ("algo.gamma=1.5", "algo.gamma"),
        ("algo.sigma0=0", "algo.sigma0"),
        ("algo.b=-3", "algo.b"),
        ("algo.name=ppo2", "algo.name"),
        ("algo.hidden_sizes=[]", "algo.hidden_sizes"),
        ("algo.activation=sigmoid", "algo.activation"),
        ("num_envs=0", "num_envs"),
        ("total_timesteps=0", "total_timesteps"),
        ("eval.interval=0", "eval.interval"),
        ("eval.episodes=0", "eval.episodes"),
        ("algo.e0=abc", "algo.e0"),
    ],
)
def test_bad_config_is_one_line_naming_the_field(override, field):
    with pytest.raises(ConfigError) as error:
        plan_run(compose_config(*TINY, override))
    message = str(error.value)
    assert message.startswith(field) and "\n" not in message


def test_acer_requires_e0_one():
    with pytest.raises(ConfigError, match="algo.e0"):
        plan_run(compose_config(*TINY, "algo=acer", "algo.e0=2"))


def test_plan_rounds_to_whole_cycles_and_chunks():
    # updates_per_step 0.25 x 4 envs = 1 update per vector step; eval.interval 400 = 100 vector steps of 4.
    plan = plan_run(compose_config(*TINY, "total_timesteps=1000"))
    assert (plan.algo.updates_per_cycle, plan.algo.vector_steps_per_cycle) == (1, 1)
    assert (plan.steps_per_chunk, plan.cycles_per_chunk, plan.num_chunks, plan.env_steps) == (400, 100, 3, 1200)
    # 1/16 update per env step with 4 envs: one update every 4 vector steps.
    plan = plan_run(compose_config(*TINY, "algo.updates_per_step=0.0625"))
    assert (plan.algo.updates_per_cycle, plan.algo.vector_steps_per_cycle) == (1, 4)
    # 2 updates per env step: 8 per vector step.
    plan = plan_run(compose_config(*TINY, "algo.updates_per_step=2"))
    assert (plan.algo.updates_per_cycle, plan.algo.vector_steps_per_cycle) == (8, 1)


def _read_csv(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_run_folder_determinism_and_one_compilation(tmp_path):
    cfg = compose_config(*TINY, "seed=3")
    summaries, reports = [], []
    for name in ("a", "b"):
        # Run a reports its progress (as Brax's trainers call progress_fn); b does not, and must write the same.
        progress_fn = (lambda step, row: reports.append((step, row))) if name == "a" else None
        with counting_traces(programs) as traces:
            summaries.append(train_module.train(cfg, tmp_path / name, log=lambda *_: None, progress_fn=progress_fn))
        # 3 chunks and 4 evaluations, each function traced (so compiled) once.
        assert traces == {"train_chunk": 1, "evaluate": 1}
    run = tmp_path / "a"
    assert {p.name for p in run.iterdir()} >= {"config.yaml", "evaluations.csv", "metrics.csv", "summary.json"}
    rows = _read_csv(run / "evaluations.csv")
    assert [int(r["step"]) for r in rows] == [0, 400, 800, 1200]
    assert set(rows[0]) >= {"step", "return_mean", "return_std", "episode_length_mean"}
    assert all(1 <= float(r["episode_length_mean"]) <= 100 for r in rows)
    summary = json.loads((run / "summary.json").read_text())
    for field in ("final_return", "aulc", "env_steps", "wall_s", "compile_s", "env_steps_per_s"):
        assert field in summary
    assert summary["env_steps"] == 1200
    assert summary["final_return"] == pytest.approx(float(rows[-1]["return_mean"]))
    # The first update follows the 50th vector step (200 steps stored): cycles 50..300 learn, one update each.
    assert summary["updates"] == 251
    # The report's updates clock counts them as the loop did (--x updates, run/records.py).
    assert records.load_run(run).clock("updates")[-1] == summary["updates"]
    config = yaml.safe_load((run / "config.yaml").read_text())
    assert config["env"]["name"] == "inverted_pendulum" and config["env"]["backend"] == "generalized"
    assert config["seed"] == 3
    assert (tmp_path / "a" / "evaluations.csv").read_text() == (tmp_path / "b" / "evaluations.csv").read_text()
    # progress_fn: once per evaluation, with that evaluation's row (and after a chunk, the chunk's metrics row too).
    assert [step for step, _ in reports] == [0, 400, 800, 1200]
    assert [row["return_mean"] for _, row in reports] == pytest.approx([float(r["return_mean"]) for r in rows])
    metrics = _read_csv(run / "metrics.csv")
    assert "train_s" not in reports[0][1]
    assert [row["train_s"] for _, row in reports[1:]] == pytest.approx([float(r["train_s"]) for r in metrics])


def test_cli_writes_run_folder(tmp_path):
    run_dir = tmp_path / "cli_run"
    result = subprocess.run(
        [sys.executable, "-m", "susacer_jax.train", *TINY, "logger.progress=true", f"hydra.run.dir={run_dir}"],
        cwd=REPO, capture_output=True, text=True, timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert "susacer_jax | devices" in result.stdout and "compile" in result.stdout
    assert "steps/s" in result.stdout and "ETA" in result.stdout
    rows = _read_csv(run_dir / "evaluations.csv")
    assert "env_x_velocity" not in rows[0]  # Brax's inverted pendulum reports no parts of its steps
    # A quiet start: neither MJX's notices about the optional Warp package nor Brax's note on its pipelines.
    assert result.stdout.startswith("susacer_jax | devices"), result.stdout[:500]
    assert "Failed to import" not in result.stdout + result.stderr
    assert "not actively being maintained" not in result.stderr
    assert len(_read_csv(run_dir / "evaluations.csv")) == 4
    assert json.loads((run_dir / "summary.json").read_text())["env_steps"] == 1200


def _cli(tmp_path, *overrides):
    return subprocess.run(
        [sys.executable, "-m", "susacer_jax.train", *TINY, *overrides, f"hydra.run.dir={tmp_path}"],
        cwd=REPO, capture_output=True, text=True, timeout=300,
    )


@pytest.mark.parametrize("override, field", [("env.name=nosuchenv", "env.name"), ("env.backend=nosuch", "env.backend"),
                                             ("algo.n=0", "algo.n")])
def test_cli_bad_input_exits_with_one_line(tmp_path, override, field):
    result = _cli(tmp_path, override)
    assert result.returncode == 2
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"error: {field}"), result.stderr
    assert not (tmp_path / "evaluations.csv").exists()


def test_cli_unknown_env_group_lists_the_options(tmp_path):
    # An unknown env=... is caught by Hydra itself, which names the group and lists the available options.
    result = _cli(tmp_path, "env=nosuchenv")
    assert result.returncode != 0
    assert "Could not find 'env/nosuchenv'" in result.stderr and "hopper" in result.stderr


@pytest.mark.parametrize("env_name, e0, te", [("ant", 4, 3e4), ("halfcheetah", 4, 3e5), ("hopper", 2, 3e5),
                                               ("walker2d", 2, 1e5)])
def test_paper_experiment_sets_the_papers_settings_per_algorithm(env_name, e0, te):
    # docs/algorithm.md ("The paper's PyBullet protocol"), configs/protocol/: one env, one update per env step,
    # lrs 3e-5 / 1e-4, n 4, b 3, 3e6 steps.
    for algo in ("susacer", "acer"):
        cfg = compose_config(f"experiment=paper_{env_name}", f"algo={algo}")
        assert (cfg.env.name, cfg.env.backend, cfg.num_envs, cfg.total_timesteps) == (env_name, "pybullet", 1, 3e6)
        assert (cfg.eval.interval, cfg.eval.episodes) == (30000, 5)
        a = cfg.algo
        assert (a.name, a.n, a.batch_size, a.buffer_size, a.learning_starts) == (algo, 4, 256, 1e6, 1e4)
        assert (a.updates_per_step, a.actor_lr, a.critic_lr, a.sigma0, a.b) == (1.0, 3e-5, 1e-4, 0.4, 3.0)
        assert (a.e0, a.te) == ((e0, te) if algo == "susacer" else (1, 0))
    # A command-line override still wins over the protocol.
    assert compose_config(f"experiment=paper_{env_name}", "algo.e0=8").algo.e0 == 8
    # Without an experiment the embedded defaults stay.
    assert compose_config(f"env={env_name}").algo.actor_lr == 1e-4


@pytest.mark.parametrize("env_name, e0", [("hopper", 2), ("halfcheetah", 4)])
def test_fine_experiments_give_both_sustained_algorithms_one_schedule(env_name, e0):
    # configs/protocol/fine_<env>_{susacer,sussac}.yaml: the exploration campaign's sustained members explore alike.
    for algo in ("susacer", "sussac"):
        cfg = compose_config(f"experiment=fine_{env_name}", f"algo={algo}")
        assert (cfg.num_envs, cfg.algo.updates_per_step, cfg.algo.e0, cfg.algo.te) == (4, 0.25, e0, 1e5)
