"""Schedules that choose themselves (core/hold_schedules.py, algo.schedule=linear|population|bandit): per-env hold
lengths, the importance weights of mixed per-step p, the bandit's statistics and assignments against worked numbers,
the schedule's clock, the settings' checks, and the three schedules inside SusACER's jitted chunk."""

import csv

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import QUIET, TINY, compose_config
from omegaconf import OmegaConf

from susacer_jax.algos.acer import BanditTrainState, TrainState
from susacer_jax.config import ConfigError
from susacer_jax.core import hold_schedules, losses, sustain
from susacer_jax.run import checkpoint
from susacer_jax.run.loop import train
from susacer_jax.run.plan import build_agent, make_env, plan_run
from susacer_jax.time_scale import scaled_config


def capped_geometric_moments(p: float, cap: int) -> tuple[float, float]:
    """Mean and variance of min(G, cap), G geometric on {1, 2, ...} with success probability p, summed exactly."""
    lengths = np.arange(1, cap + 1)
    probs = p * (1 - p) ** (lengths - 1)
    probs[-1] = (1 - p) ** (cap - 1)  # every hold that reaches the cap ends there
    mean = float(np.sum(lengths * probs))
    return mean, float(np.sum(lengths**2 * probs) - mean**2)


def test_per_env_hold_lengths_are_geometric_with_each_envs_own_mean_capped_at_the_limit():
    arms, cap, num_envs, steps = (1.0, 2.0, 4.0, 8.0), 6, 16, 6000
    arm = hold_schedules.population_arms(num_envs, len(arms))
    p = 1.0 / hold_schedules.arm_holds(jnp.asarray(arms), jnp.int32(0), 0.0)[arm]  # [num_envs], one per env

    def step(carry, key):
        state = carry
        keys = jax.random.split(key, num_envs)
        candidate = jnp.zeros((num_envs, 1))
        decision = jax.vmap(sustain.decide, in_axes=(0, 0, 0, 0, 0, 0, None))(
            keys, candidate, state.previous_action, state.hold_length, state.episode_start, p, cap)
        return sustain.advance(state, decision, jnp.zeros(num_envs, bool)), decision.new

    state = sustain.init_sustain_state(num_envs, 1)
    _, new = jax.lax.scan(step, state, jax.random.split(jax.random.PRNGKey(3), steps))
    new = np.asarray(new)  # [steps, num_envs]
    for k, expected_hold in enumerate(arms):
        holds = []
        for env in np.flatnonzero(np.asarray(arm) == k):
            starts = np.flatnonzero(new[:, env])
            holds.extend(np.diff(starts))  # complete holds only
        holds = np.asarray(holds)
        mean, variance = capped_geometric_moments(1.0 / expected_hold, cap)
        assert holds.max() <= cap
        # 4 standard errors of the mean: a false alarm about once in 16000 runs per arm
        assert abs(holds.mean() - mean) <= 4 * np.sqrt(variance / len(holds)), (expected_hold, holds.mean(), mean)
        # and the whole distribution: each length's frequency within 4 binomial std of its probability
        lengths = np.arange(1, cap + 1)
        probs = (1 / expected_hold) * (1 - 1 / expected_hold) ** (lengths - 1)
        probs[-1] = (1 - 1 / expected_hold) ** (cap - 1)
        freq = np.array([np.mean(holds == length) for length in lengths])
        assert np.all(np.abs(freq - probs) <= 4 * np.sqrt(probs * (1 - probs) / len(holds)) + 1e-12)
    # E = 1 holds nothing: every step is new
    assert new[:, np.asarray(arm) == 0].all()


def test_importance_weights_with_mixed_per_step_p_equal_the_hand_worked_formulas():
    # One trajectory of 4 steps collected by envs of different arms (the stored p changes from step to step):
    # j=0 new (the start), j=1 sustained at p_1 = 1/4, j=2 new by choice at p_2 = 1/2, j=3 forced at p_3 = 1/8.
    # The target's p is 1/3. Policy log ratios log pi/mu: 0.1, (unused), -0.2, 0.3.
    log_now = jnp.array([[0.1, 0.0, -0.2, 0.3]])
    log_behaviour = jnp.zeros((1, 4))
    new = jnp.array([[True, False, True, True]])
    forced = jnp.array([[False, False, False, True]])
    p_behaviour = jnp.array([[0.5, 0.25, 0.5, 0.125]])
    got = losses.log_importance_ratios(log_now, log_behaviour, new, forced, jnp.float32(1 / 3), p_behaviour,
                                       jnp.array([4]))
    # by hand: rho_0 = e^0.1; rho_1 = (1 - 1/3) / (1 - 1/4) = 8/9; rho_2 = (1/3) / (1/2) * e^-0.2 = 2/3 e^-0.2;
    # rho_3 = e^0.3 (a forced choice carries no p).
    expected = np.log([np.exp(0.1), 8 / 9, 2 / 3 * np.exp(-0.2), np.exp(0.3)])
    np.testing.assert_allclose(np.asarray(got)[0], expected, rtol=1e-6)
    rho, _ = losses.truncated_weights(got, jnp.float32(3.0))
    products = np.cumprod(np.exp(expected))
    np.testing.assert_allclose(np.asarray(rho)[0], 3.0 * np.tanh(products / 3.0), rtol=1e-6)


def test_a_bandit_update_on_a_worked_example():
    # 6 envs on 3 arms (0, 1, 2, 0, 1, 2); envs 0, 1, 3, 5 end with returns 1, 2, 3, 4.
    bandit = hold_schedules.bandit_init(6, 3, window=4)
    ended = jnp.array([True, True, False, True, False, True])
    returns = jnp.array([1.0, 2.0, 99.0, 3.0, 99.0, 4.0])  # 99: not ended, never read
    bandit = hold_schedules.bandit_record(bandit, ended, returns)
    # the first episodes set the baseline to their mean 2.5 and the spread to their mean square deviation 1.25
    assert float(bandit.baseline) == pytest.approx(2.5)
    assert float(bandit.spread) == pytest.approx(1.25)
    z = (np.array([1.0, 2.0, 3.0, 4.0]) - 2.5) / np.sqrt(1.25)
    np.testing.assert_allclose(np.asarray(bandit.signals), [[z[0], z[2], 0, 0], [z[1], 0, 0, 0], [z[3], 0, 0, 0]],
                               rtol=1e-6)
    np.testing.assert_array_equal(bandit.count, [2, 1, 1])
    mean, std = hold_schedules.arm_posteriors(bandit)
    # N(0, 1) prior, unit noise: mean S / (n + 1), std 1 / sqrt(n + 1)
    np.testing.assert_allclose(mean, [(z[0] + z[2]) / 3, z[1] / 2, z[3] / 2], rtol=1e-6)
    np.testing.assert_allclose(std, [1 / np.sqrt(3), 1 / np.sqrt(2), 1 / np.sqrt(2)], rtol=1e-6)

    # Two more episodes (envs 0, 2: arms 0 and 2, returns 5 and 0): 6 episodes, rate max(2/6, 1 - (11/12)^2) = 1/3.
    second = hold_schedules.bandit_record(bandit, jnp.array([True, False, True, False, False, False]),
                                          jnp.array([5.0, 0, 0.0, 0, 0, 0]))
    baseline = 2.5 + (2.5 - 2.5) / 3
    spread = 1.25 + ((((5 - baseline) ** 2 + (0 - baseline) ** 2) / 2) - 1.25) / 3
    assert float(second.baseline) == pytest.approx(baseline)
    assert float(second.spread) == pytest.approx(spread)
    assert float(second.signals[0, 2]) == pytest.approx((5 - baseline) / np.sqrt(spread), rel=1e-5)
    assert float(second.signals[2, 1]) == pytest.approx((0 - baseline) / np.sqrt(spread), rel=1e-5)

    # Past the memory of window * K = 12 episodes the statistics forget at rate 1 - (1 - 1/12)^m.
    late = bandit._replace(episodes=jnp.int32(100))
    late = hold_schedules.bandit_record(late, jnp.array([True, False, False, False, False, False]),
                                        jnp.array([10.0, 0, 0, 0, 0, 0]))
    assert float(late.baseline) == pytest.approx(2.5 + (10 - 2.5) / 12)

    # The ring wraps: arm 0's fifth and sixth signals overwrite its first two slots.
    full = bandit._replace(count=jnp.array([4, 1, 1], jnp.int32))
    wrapped = hold_schedules.bandit_record(full, jnp.array([True, False, False, True, False, False]),
                                           jnp.array([7.0, 0, 0, 7.0, 0, 0]))
    assert int(wrapped.count[0]) == 6
    assert float(wrapped.signals[0, 0]) == pytest.approx(float(wrapped.signals[0, 1]))
    assert float(wrapped.signals[0, 0]) > 0 and float(wrapped.signals[0, 2]) == 0.0


def test_the_bandit_sends_starting_envs_to_the_clearly_best_arm_and_leaves_the_others():
    window, num_envs = 400, 64
    bandit = hold_schedules.bandit_init(num_envs, 3, window)
    # arm 2 has 400 signals of +2, the others of -2: posterior stds 0.05, so every draw prefers arm 2
    signals = jnp.stack([jnp.full((window,), -2.0), jnp.full((window,), -2.0), jnp.full((window,), 2.0)])
    bandit = bandit._replace(signals=signals, count=jnp.full((3,), window, jnp.int32))
    starting = jnp.arange(num_envs) < 40
    assigned = hold_schedules.bandit_assign(bandit, jax.random.PRNGKey(0), starting, floor=0.0)
    np.testing.assert_array_equal(assigned.arm[:40], 2)
    np.testing.assert_array_equal(assigned.arm[40:], bandit.arm[40:])  # mid-episode envs keep their arm
    # floor = 1: every starting env draws its arm uniformly
    uniform = hold_schedules.bandit_assign(bandit._replace(arm=jnp.zeros(4096, jnp.int32)), jax.random.PRNGKey(1),
                                           jnp.ones(4096, bool), floor=1.0)
    counts = np.asarray(hold_schedules.shares(uniform.arm, 3))
    # binomial(4096, 1/3): std 30.2; 5 std
    assert np.all(np.abs(counts - 4096 / 3) < 5 * np.sqrt(4096 * (1 / 3) * (2 / 3)))


def test_shares_always_sum_to_the_number_of_envs():
    num_envs, num_arms = 10, 4
    assert np.asarray(hold_schedules.shares(hold_schedules.population_arms(num_envs, num_arms), num_arms)).tolist() \
        == [3, 3, 2, 2]  # the population's shares differ by at most one
    bandit = hold_schedules.bandit_init(num_envs, num_arms, window=3)
    key = jax.random.PRNGKey(5)
    for _ in range(50):
        key, end_key, return_key, assign_key = jax.random.split(key, 4)
        ended = jax.random.uniform(end_key, (num_envs,)) < 0.5
        bandit = hold_schedules.bandit_record(bandit, ended, jax.random.normal(return_key, (num_envs,)))
        bandit = hold_schedules.bandit_assign(bandit, assign_key, ended, floor=0.2)
        assert int(jnp.sum(hold_schedules.shares(bandit.arm, num_arms))) == num_envs
        assert 0 <= int(bandit.arm.min()) and int(bandit.arm.max()) < num_arms


def test_arms_decay_as_the_linear_schedule_does_and_the_clock_counts_what_it_says():
    arms = jnp.array([1.0, 4.0, 8.0])
    np.testing.assert_allclose(hold_schedules.arm_holds(arms, jnp.float32(50.0), 100.0), [1.0, 2.5, 4.5])
    np.testing.assert_allclose(hold_schedules.arm_holds(arms, jnp.float32(500.0), 100.0), [1.0, 1.0, 1.0])
    np.testing.assert_allclose(hold_schedules.arm_holds(arms, jnp.float32(1e9), 0.0), [1.0, 4.0, 8.0])  # no decay
    np.testing.assert_allclose(
        hold_schedules.arm_holds(jnp.array([4.0]), jnp.float32(30.0), 100.0),
        sustain.expected_hold_length(jnp.float32(30.0), jnp.float32(4.0), jnp.float32(100.0))[None])
    env_steps, updates = jnp.int32(6400), jnp.int32(300)
    assert float(hold_schedules.clock_time("total", env_steps, updates, 64)) == 6400
    assert float(hold_schedules.clock_time("per_env", env_steps, updates, 64)) == 100
    assert float(hold_schedules.clock_time("updates", env_steps, updates, 64)) == 300


def _agent(*overrides):
    cfg = compose_config(*TINY, *overrides)
    plan = plan_run(cfg)
    return build_agent(plan, make_env(cfg, cfg.num_envs)), plan


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (("algo.arms=[0.5,2]",), r"^algo\.arms=\[0\.5, 2\] must be a non-empty list of expected hold lengths, each "),
        (("algo.arms=[]",), r"^algo\.arms=\[\] must be a non-empty list"),
        (("algo.arms=[2,2]",), r"^algo\.arms=\[2, 2\] must not repeat"),
        (("algo.schedule=greedy",), r"^algo\.schedule='greedy' is not one of: linear, population, bandit$"),
        (("algo.schedule_clock=episodes",), r"^algo\.schedule_clock='episodes' is not one of: total, per_env, updates"),
        (("algo.arms_te=-1",), r"^algo\.arms_te=-1 must be >= 0"),
        (("algo.bandit_window=0",), r"^algo\.bandit_window=0 must be >= 1"),
        (("algo.bandit_floor=1.5",), r"^algo\.bandit_floor=1\.5 must be <= 1"),
    ],
)
def test_bad_schedule_settings_stop_with_one_line_naming_the_field(overrides, message):
    schedule = () if any(o.startswith("algo.schedule=") for o in overrides) else ("algo.schedule=bandit",)
    with pytest.raises(ConfigError, match=message) as error:
        plan_run(compose_config(*TINY, *schedule, *overrides))
    assert "\n" not in str(error.value)


def test_a_schedule_other_than_linear_is_for_susacer_alone():
    with pytest.raises(ConfigError, match=r"^algo\.schedule=population is for algo=susacer \(algo=acer"):
        plan_run(compose_config(*TINY, "algo=acer", "algo.schedule=population"))


def test_a_population_of_one_arm_at_e0_is_the_linear_schedule():
    common = ("algo.e0=4", "algo.te=600", "algo.n=4")
    linear, plan = _agent(*common)
    population, population_plan = _agent(*common, "algo.schedule=population", "algo.arms=[4]", "algo.arms_te=600")
    key = jax.random.PRNGKey(0)
    ours, _ = jax.jit(linear.train_chunk, static_argnums=1)(linear.init(key, plan.hyper), 100)
    theirs, metrics = jax.jit(population.train_chunk, static_argnums=1)(
        population.init(key, population_plan.hyper), 100)
    assert type(theirs) is TrainState  # no new state: a population's arms are the envs' indices
    # The same sustain decisions at every step; the numbers agree to float32 rounding (the arms' T_E is a
    # constant of the program where the linear one's is a swept array, so XLA computes t / T_E another way).
    for flags in ("new", "forced"):
        np.testing.assert_array_equal(getattr(ours.replay.data, flags), getattr(theirs.replay.data, flags))
    for a, b in zip(jax.tree.leaves(ours), jax.tree.leaves(theirs), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    assert float(metrics["share_E4"]) == 1.0


def test_a_population_collects_each_envs_steps_with_its_own_p():
    agent, plan = _agent("algo.schedule=population", "algo.arms=[1,4]", "algo.e0=2", "algo.te=0")
    state, metrics = jax.jit(agent.train_chunk, static_argnums=1)(agent.init(jax.random.PRNGKey(1), plan.hyper), 60)
    stored = state.replay.data  # [capacity, num_envs, ...]: 240 steps of 4 envs (arms 1, 4, 1, 4)
    written = 60  # one vector step per cycle
    p = np.asarray(stored.p[:written])
    np.testing.assert_array_equal(p[:, [0, 2]], 1.0)
    np.testing.assert_array_equal(p[:, [1, 3]], 0.25)
    new = np.asarray(stored.new[:written])
    assert new[:, [0, 2]].all() and not new[:, [1, 3]].all()
    assert float(metrics["share_E1"]) == float(metrics["share_E4"]) == 0.5
    assert float(metrics["behaviour_hold"]) == pytest.approx(2.5)
    # the target keeps the linear schedule (E_0 2, T_E 0: E = 1 from the start)
    assert float(metrics["expected_hold"]) == 1.0


def test_a_bandit_run_moves_slots_records_episodes_and_logs_its_shares():
    agent, plan = _agent("algo.schedule=bandit", "algo.arms=[1,2,4]", "algo.bandit_window=4")
    chunk = jax.jit(agent.train_chunk, static_argnums=1)
    state = agent.init(jax.random.PRNGKey(2), plan.hyper)
    assert isinstance(state, BanditTrainState)
    state, metrics = chunk(state, 150)  # 600 env steps of a 100-step pendulum: dozens of episodes end
    assert int(jnp.sum(state.bandit.count)) == int(state.bandit.episodes) > 10
    shares = [float(metrics[f"share_E{e}"]) for e in (1, 2, 4)]
    assert sum(shares) == pytest.approx(1.0)
    assert {f"signal_E{e}" for e in (1, 2, 4)} <= set(metrics)
    # every stored step's p is the p of the arm its env held then
    p = np.unique(np.asarray(state.replay.data.p[:150]))
    assert set(np.round(p, 6)) <= {1.0, 0.5, 0.25}


def test_time_scale_keeps_the_arms_in_seconds_and_an_update_clock_in_updates():
    cfg = compose_config(*TINY, "env.time_scale=4", "algo.schedule=bandit", "algo.arms=[1,2]", "algo.arms_te=100",
                         "algo.te=1000")
    scaled = scaled_config(cfg)
    assert list(scaled.algo.arms) == [1, 8] and scaled.algo.arms_te == 400 and scaled.algo.te == 4000
    updates = scaled_config(OmegaConf.merge(cfg, {"algo": {"schedule_clock": "updates"}}))
    assert list(updates.algo.arms) == [1, 8] and updates.algo.arms_te == 100 and updates.algo.te == 1000


BANDIT = ["algo.schedule=bandit", "algo.arms=[1,3]"]
TIMING = {"wall_s", "train_s"}  # wall-clock columns of metrics.csv


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def bandit_run(tmp_path_factory):
    """A tiny bandit run, 1200 steps (evaluations at 0, 400, 800, 1200, a checkpoint at each)."""
    folder = tmp_path_factory.mktemp("bandit") / "run"
    assert train(compose_config(*TINY, *BANDIT), folder, log=QUIET)["env_steps"] == 1200
    return folder


def test_a_bandit_runs_shares_and_statistics_reach_metrics_csv_and_tensorboard(bandit_run):
    from test_lifecycle import _read_scalars

    rows = _rows(bandit_run / "metrics.csv")
    assert len(rows) == 3
    for row in rows:
        assert float(row["share_E1"]) + float(row["share_E3"]) == pytest.approx(1.0)
        assert 1.0 <= float(row["behaviour_hold"]) <= 3.0
        assert {"signal_E1", "signal_E3", "hold_E1", "hold_E3"} <= set(row)
    scalars = _read_scalars(bandit_run / "tensorboard")
    assert {"train/share_E1", "train/share_E3", "train/signal_E3"} <= set(scalars)


def test_a_bandit_run_resumes_to_the_same_evaluations(bandit_run, tmp_path):
    """The bandit's state is part of the checkpoint: 800 steps, resumed to 1200, equal the uninterrupted run."""
    task = [f"resume={tmp_path}", "total_timesteps=1200"]
    train(compose_config(*TINY, *BANDIT, "total_timesteps=800"), tmp_path, log=QUIET)
    train(checkpoint.resume_config(tmp_path, task, compose_config(*TINY, *task)), tmp_path, log=QUIET)
    assert (tmp_path / "evaluations.csv").read_text() == (bandit_run / "evaluations.csv").read_text()
    for ours, theirs in zip(_rows(tmp_path / "metrics.csv"), _rows(bandit_run / "metrics.csv"), strict=True):
        assert {k: v for k, v in ours.items() if k not in TIMING} == {k: v for k, v in theirs.items()
                                                                      if k not in TIMING}


@pytest.mark.parametrize("algo", ["susacer", "sussac"])
def test_the_clock_setting_moves_the_target_schedule_of_susacer_and_sussac(algo):
    # E_0 4, T_E 800 on 4 envs: at 1600 env steps (400 per env) and 200 updates, E_t is 1 (total), 2.5 (per_env:
    # 400 / 800) or 3.25 (updates: 200 / 800)
    expected = {"total": 1.0, "per_env": 2.5, "updates": 3.25}
    for clock, hold in expected.items():
        agent, plan = _agent(f"algo={algo}", "algo.e0=4", "algo.te=800", f"algo.schedule_clock={clock}")
        state = agent.init(jax.random.PRNGKey(0), plan.hyper)._replace(env_steps=jnp.int32(1600),
                                                                         updates=jnp.int32(200))
        if algo == "susacer":
            got = float(agent.schedule(agent.clock(state), state.hyper).expected_hold)
        else:
            got = 1.0 / float(agent.new_action_probability(state))
        assert got == pytest.approx(hold), clock
