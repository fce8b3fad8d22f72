"""What env.time_scale=k does to a run's config (susacer_jax/time_scale.py): the discount in seconds, the options
that keep budgets, the sustain schedule, horizons and updates in seconds, bad input, a campaign's step counts, and a
tiny run at k = 3 whose evaluations line up with k = 1's in simulated seconds."""

import csv
import dataclasses

import pytest
import yaml

from susacer_jax import campaign as campaign_lib
from susacer_jax.config import ConfigError
from susacer_jax.run.loop import train
from susacer_jax.run.plan import plan_run
from susacer_jax.time_scale import scaled_config
from tests.conftest import QUIET, TINY, compose_config

K = 3


def test_k_1_changes_nothing():
    cfg = compose_config("algo=susacer")
    assert scaled_config(cfg) is cfg


def test_susacer_settings_are_kept_in_seconds():
    cfg = compose_config("algo=susacer", f"env.time_scale={K}")
    scaled = scaled_config(cfg)
    assert scaled.algo.gamma ** K == pytest.approx(cfg.algo.gamma, rel=1e-12)  # the same discount per second
    assert scaled.algo.gamma == pytest.approx(0.99 ** (1 / 3), rel=1e-12)
    for path, factor in [("total_timesteps", K), ("eval.interval", K), ("algo.learning_starts", K),
                         ("algo.buffer_size", K), ("algo.e0", K), ("algo.te", K), ("algo.n", K),
                         ("algo.updates_per_step", 1 / K)]:
        group, _, leaf = path.rpartition(".")
        before = (cfg[group] if group else cfg)[leaf]
        after = (scaled[group] if group else scaled)[leaf]
        assert after == pytest.approx(before * factor, rel=1e-12), path
    # Unscaled: rates per update and the algorithm's other numbers.
    for leaf in ("actor_lr", "critic_lr", "batch_size", "sigma0", "b"):
        assert scaled.algo[leaf] == cfg.algo[leaf], leaf
    assert cfg.algo.n == 4 and cfg.env.time_scale == K  # the given config is left as it was


@pytest.mark.parametrize("option", ["budget", "schedule", "horizon", "updates"])
def test_each_option_off_leaves_its_settings(option):
    cfg = compose_config("algo=susacer", f"env.time_scale={K}", f"keep_in_seconds.{option}=false")
    scaled = scaled_config(cfg)
    paths = {"budget": ["total_timesteps", "eval.interval", "algo.learning_starts", "algo.buffer_size"],
             "schedule": ["algo.e0", "algo.te"], "horizon": ["algo.n"], "updates": ["algo.updates_per_step"]}
    for path in paths[option]:
        group, _, leaf = path.rpartition(".")
        assert (scaled[group] if group else scaled)[leaf] == (cfg[group] if group else cfg)[leaf], path
    assert scaled.algo.gamma == pytest.approx(0.99 ** (1 / K))  # the discount is always in seconds


def test_a_baseline_without_sustain_stays_one():
    scaled = scaled_config(compose_config("algo=acer", f"env.time_scale={K}"))
    assert scaled.algo.e0 == 1
    scaled = scaled_config(compose_config("algo=sac", f"env.time_scale={K}"))
    assert scaled.algo.e0 == 1


def test_ppo_keeps_its_rollout_and_updates_in_seconds():
    cfg = compose_config("algo=ppo", f"env.time_scale={K}")
    scaled = scaled_config(cfg)
    assert scaled.algo.gae_lambda ** K == pytest.approx(cfg.algo.gae_lambda, rel=1e-12)
    assert scaled.algo.horizon == cfg.algo.horizon * K
    assert scaled.algo.minibatch_size == cfg.algo.minibatch_size * K  # as many minibatches per rollout
    assert scaled.algo.epochs == cfg.algo.epochs


def test_plan_counts_env_steps_of_the_finer_control():
    plan_1 = plan_run(compose_config(*TINY))
    plan_k = plan_run(compose_config(*TINY, f"env.time_scale={K}", "algo.updates_per_step=0.75"))
    assert plan_k.env_steps == K * plan_1.env_steps
    assert plan_k.steps_per_chunk == K * plan_1.steps_per_chunk
    assert plan_k.num_chunks == plan_1.num_chunks
    assert float(plan_k.hyper.gamma) == pytest.approx(0.99 ** (1 / K), rel=1e-6)


@pytest.mark.parametrize("bad", ["0", "-2", "2.5", "true", "fast"])
def test_bad_time_scale_is_one_line_naming_the_field(bad):
    with pytest.raises(ConfigError, match=r"^env\.time_scale=") as error:
        plan_run(compose_config(*TINY, f"env.time_scale={bad}"))
    assert "\n" not in str(error.value)


def test_bad_keep_option_is_one_line_naming_the_field():
    with pytest.raises(ConfigError, match=r"^keep_in_seconds\.budget=3 must be true or false$"):
        plan_run(compose_config(*TINY, "env.time_scale=2", "keep_in_seconds.budget=3"))
    with pytest.raises(ConfigError, match=r"^keep_in_seconds\.seconds is not an option"):
        plan_run(compose_config(*TINY, "env.time_scale=2", "+keep_in_seconds.seconds=true"))


def test_a_check_that_fails_on_a_scaled_number_says_so():
    # 64 envs at 1/16 update per env step make 4 updates per vector step; at k = 3 that is 4/3, not whole.
    with pytest.raises(ConfigError, match=r"^algo\.updates_per_step=.*\(at env\.time_scale=3, after keep_in_seconds"):
        plan_run(compose_config("algo=susacer", "env.time_scale=3"))


def test_a_campaign_counts_a_time_scaled_budget_in_env_steps(tmp_path):
    spec = {"root": str(tmp_path / "results"), "workers": 1,
            "overrides": ["eval.interval=400", "env.episode_length=60", "algo.learning_starts=200",
                          "algo.batch_size=16", "algo.buffer_size=4000"],
            "grids": [{"experiments": ["paper_hopper"], "algos": ["susacer"], "seeds": [0], "budget": 1200,
                       "tag": "k3", "overrides": [f"env.time_scale={K}"]}]}
    path = tmp_path / "k3.yaml"
    path.write_text(yaml.safe_dump(spec))
    (point,) = campaign_lib.load(str(path)).points
    assert point.run_dir.parent.name == "hopper-susacer-k3"
    assert (point.steps_per_budget, point.env_steps) == (K, K * 1200)
    job = campaign_lib.Job(point, 1200)
    state = campaign_lib.PointState(step=1200, finished=True, running=False, steps_per_s=None)
    assert not campaign_lib.job_done(job, state)  # 1200 env steps are a third of the simulated time
    assert campaign_lib.job_done(job, dataclasses.replace(state, step=K * 1200))


def _evaluations(run_dir):
    with open(run_dir / "evaluations.csv") as f:
        return list(csv.DictReader(f))


def test_a_run_at_k_3_evaluates_at_the_same_simulated_seconds(tmp_path):
    """The same config at k = 1 and k = 3 (n kept, for a short compile): three times the env steps, evaluations at
    the same simulated times, episodes as long in seconds."""
    common = [*TINY, "algo=susacer", "algo.e0=3", "algo.te=1000", "keep_in_seconds.horizon=false"]
    train(compose_config(*common), tmp_path / "k1", log=QUIET)
    train(compose_config(*common, f"env.time_scale={K}", "algo.updates_per_step=0.75"), tmp_path / "k3", log=QUIET)
    k1, k3 = _evaluations(tmp_path / "k1"), _evaluations(tmp_path / "k3")
    assert [int(r["step"]) * K for r in k1] == [int(r["step"]) for r in k3]
    assert [r["seconds"] for r in k1] == [r["seconds"] for r in k3]
    assert float(k1[-1]["seconds"]) == pytest.approx(1200 * 0.04)  # inverted_pendulum (generalized): dt 0.04 s
