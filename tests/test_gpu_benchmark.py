"""benchmarks/gpu.py: the sizing rule for large num_envs worked out by hand, what the rule's replay needs on an
accelerator, and the script run end to end at a tiny size on the CPU, so that it still runs when a device is lent."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import gpu  # noqa: E402
import wall_clock  # noqa: E402


def _sized(trainer, num_envs):
    overrides = gpu.sized_overrides(trainer, gpu.base_config("ant", trainer), num_envs, ppo_steps=6_000_000)
    return dict(o.split("=", 1) for o in overrides)


def test_the_sizing_rule_keeps_the_defaults_at_64_envs_and_what_each_env_sees_at_4096():
    # At the defaults' 64 envs the rule gives the defaults (algo/susacer.yaml and config.yaml of susacer_jax/configs/).
    assert _sized("susacer", 64) == {
        "num_envs": "64", "algo.buffer_size": "1000000", "algo.learning_starts": "10000", "algo.te": "30000",
        "algo.batch_size": "256", "algo.updates_per_step": "0.0625", "total_timesteps": "2000000",
        "eval.interval": "30000"}
    # 4096 envs: r = 64. Per env: 15625 stored rows, 156.25 warm-up steps, E_t falling over 468.75 of its steps,
    # 31250 steps in all, an evaluation every 468.75; 4 updates of 16384 windows per vector step, so 16 windows
    # per env step as at 64 envs (256 / 16).
    sized = _sized("susacer", 4096)
    assert sized == {
        "num_envs": "4096", "algo.buffer_size": "64000000", "algo.learning_starts": "640000", "algo.te": "1920000",
        "algo.batch_size": "16384", "algo.updates_per_step": "0.0009765625", "total_timesteps": "128000000",
        "eval.interval": "1920000"}
    assert float(sized["algo.updates_per_step"]) * 4096 == 4
    assert int(sized["algo.batch_size"]) * float(sized["algo.updates_per_step"]) == 16
    # Our PPO: wall_clock.py's 6e6 steps and an evaluation every 2.5e5 at 64 envs; 8 minibatches of each rollout of
    # 4096 x 32 steps, as of 64 x 32 at 64 envs.
    assert _sized("ppo", 4096) == {"algo": "ppo", "num_envs": "4096", "algo.minibatch_size": "16384",
                                   "total_timesteps": "384000000", "eval.interval": "16000000"}
    assert _sized("ppo", 64)["algo.minibatch_size"] == "256"


@pytest.mark.parametrize("num_envs", [8, 1024, 4096])
def test_the_sized_configs_pass_every_check(num_envs):
    from hydra import compose, initialize_config_dir

    from susacer_jax.run.plan import plan_run

    for trainer in ("susacer", "ppo"):
        overrides = [f"{k}={v}" for k, v in _sized(trainer, num_envs).items()]
        with initialize_config_dir(config_dir=wall_clock.CONFIG_DIR, version_base="1.3"):
            plan = plan_run(compose("config", overrides=["env=ant", *overrides]))
        if trainer == "susacer":
            assert plan.algo.capacity_per_env == 15625 and plan.algo.batch_size == 4 * num_envs
            assert (plan.algo.updates_per_cycle, plan.algo.vector_steps_per_cycle) == (4, 1)
        else:
            assert num_envs * plan.algo.horizon // plan.algo.minibatch_size == 8


def test_brax_ppo_settings_are_the_published_ones_at_4096_and_scaled_below():
    published = gpu.brax_ppo_settings(4096)
    assert published == dict(wall_clock.BRAX_PPO_ANT, num_timesteps=50_000_000, episode_length=1000, num_evals=25)
    scaled = gpu.brax_ppo_settings(1024)
    assert (scaled["num_envs"], scaled["batch_size"], scaled["num_timesteps"]) == (1024, 512, 12_500_000)
    for settings in (published, scaled, gpu.brax_ppo_settings(8)):
        # Brax's PPO needs batch * minibatches to be a whole number of vector steps: 16 at every size.
        assert settings["batch_size"] * settings["num_minibatches"] == 16 * settings["num_envs"]
    tiny = gpu.brax_ppo_settings(8, tiny=True)
    # batch 4 * 32 minibatches * unroll 5 = 640 env steps per training step, four of them.
    assert (tiny["num_timesteps"], tiny["episode_length"], tiny["hidden"]) == (2560, 50, 16)


def test_merged_overrides_take_the_later_value_of_a_key():
    assert gpu.merged(["a=1", "b=2"], ["c=3", "a=4"], []) == ["b=2", "c=3", "a=4"]


def test_steps_per_s_while_learning_leaves_out_the_first_interval():
    # wall_s, env_steps, return, x_velocity: compiled by 40 s, the first interval (warm-up, or Brax's compilation)
    # ends at 100 s, then 3000 steps in 20 s.
    rows = np.array([[40.0, 0, 0, 0], [100.0, 1000, 0, 0], [110.0, 2500, 0, 0], [120.0, 4000, 0, 0]])
    assert gpu.steps_per_s_while_learning(rows) == 150.0
    assert gpu.steps_per_s_while_learning(rows[:2]) is None


def test_the_rules_replay_at_4096_ant_envs_needs_16_9_gb_and_stops_on_a_smaller_device():
    from hydra import compose, initialize_config_dir

    from susacer_jax.algos import lookup
    from susacer_jax.config import ConfigError
    from susacer_jax.run.plan import check_memory, make_env, plan_run

    overrides = [f"{k}={v}" for k, v in _sized("susacer", 4096).items()]
    with initialize_config_dir(config_dir=wall_clock.CONFIG_DIR, version_base="1.3"):
        cfg = compose("config", overrides=["env=ant", "env.backend=generalized", *overrides])
    plan = plan_run(cfg)
    env = make_env(cfg, 4096)
    agent = lookup(plan.algo_name).make(env, plan.algo)  # build_agent would check against this machine's memory
    # Ant's row: obs and next_obs 27 * 4 each, action 8 * 4, reward, log_prob, p 4 each, 4 bools: 264 bytes;
    # 15625 rows per env * 4096 envs * 264 = 16.9e9 bytes, beside about 0.1 GB of the rest of the train state.
    check_memory(plan, agent, env, memory=(int(59.6 * 2**30), "an 80 GB GPU's default pool (75%)"))
    with pytest.raises(ConfigError, match=r"^algo\.buffer_size=64000000 needs 16896000000 bytes \(15\.74 GiB: "
                                          r"15625 rows per env x num_envs=4096 x 264 bytes\), .* of a 16 GB GPU's "
                                          r"default pool; algo\.buffer_size <= \d+ fits$"):
        check_memory(plan, agent, env, memory=(12 * 2**30, "a 16 GB GPU's default pool"))


def test_a_run_that_stops_with_an_error_keeps_the_line_and_writes_no_curve(tmp_path, monkeypatch):
    import argparse

    from susacer_jax.config import ConfigError

    line = "algo.buffer_size=64000000 needs 16896000000 bytes (...)"

    def refused(*_):
        raise ConfigError(line)

    monkeypatch.setattr(wall_clock, "run_ours", refused)
    args = argparse.Namespace(env="ant", budget_s=60.0, out=str(tmp_path), ppo_steps=6_000_000, tiny=False)
    figures = gpu.run_cell("mjx", 4096, "susacer", 0, args)
    assert figures["error"] == line and figures["evaluations"] == 0 and figures["env_steps_per_s"] is None
    assert "algo.buffer_size=64000000" in figures["settings"]["overrides"]
    assert not list(tmp_path.rglob("*.csv"))


def _script(out, *flags):
    """benchmarks/gpu.py as its documentation runs it: its JSON line and its stderr."""
    done = subprocess.run([sys.executable, "benchmarks/gpu.py", "--out", str(out), *flags], cwd=ROOT,
                          capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=1200)
    assert done.returncode == 0, done.stderr[-3000:]
    lines = done.stdout.splitlines()
    assert len(lines) == 1, done.stdout  # the JSON line alone
    return json.loads(lines[0]), done.stderr


def _check_runs(result, out, env_name, trainers, budget_s):
    assert result["benchmark"] == "gpu" and result["env"] == env_name and result["tiny"] is True
    assert [r["trainer"] for r in result["runs"]] == trainers
    for run in result["runs"]:
        assert run["error"] is None, run
        assert run["num_envs"] == 8 and run["backend"] == "generalized" and run["device"].startswith("cpu")
        assert run["env_steps_per_s"] > 0 and np.isfinite(run["return_at_budget"]) and run["evaluations"] >= 3
        assert run["compile_s"] > 0 and run["first_eval_s"] > 0
        assert run["peak_device_bytes"] is None and run["device_bytes_limit"] is None  # a CPU reports none
        # wall_clock.py's CSV, which it reads and draws
        where = out / "generalized-8envs"
        rows = wall_clock.read_run(wall_clock.run_path(where, env_name, run["trainer"], 0, budget_s))
        assert len(rows) == run["evaluations"] and rows[-1, 1] == run["env_steps"]
    assert (out / "generalized-8envs" / f"wall_clock_{env_name}_{budget_s:g}s.png").stat().st_size > 0


def test_the_script_runs_end_to_end_at_a_tiny_size_and_a_second_call_reruns_nothing(tmp_path):
    # inverted pendulum, the quickest Brax env to compile, our SusACER only: the script's whole path (a run's own
    # process, the sizing rule, the CSV, the figures, the curves) in the default run. All trainers on ant: below.
    flags = ["--env", "inverted_pendulum", "--tiny", "--env-sizes", "8", "--backends", "generalized",
             "--trainers", "susacer", "--budget-s", "600"]
    result, _ = _script(tmp_path, *flags)
    _check_runs(result, tmp_path, "inverted_pendulum", ["susacer"], 600.0)
    again, stderr = _script(tmp_path, *flags)
    assert again["runs"] == result["runs"] and "seed 0: 600 s" not in stderr  # stored: not run again


@pytest.mark.slow
def test_the_script_runs_every_trainer_on_ant_at_a_tiny_size(tmp_path):
    # Almost all of it compilation: about 3.5 minutes on a loaded 2-core CPU from an empty compile cache, 1 with a
    # warm one.
    result, _ = _script(tmp_path, "--tiny", "--env-sizes", "8", "--backends", "generalized", "--budget-s", "600")
    _check_runs(result, tmp_path, "ant", ["susacer", "ppo", "brax_ppo"], 600.0)
    by_trainer = {r["trainer"]: r for r in result["runs"]}
    assert "algo.buffer_size=125000" in by_trainer["susacer"]["settings"]["overrides"]  # the rule at 8 envs
    assert by_trainer["brax_ppo"]["settings"]["batch_size"] == 4
