"""Coloured (1/f^beta) exploration noise for SAC and SusSAC (``algo.noise_beta``, susacer_jax/algos/sac.py): the
config checks and the default T, the noise a SAC agent feeds its policy while it collects, the white path left
exactly as it was, tiny runs end to end, a sweep over noise_beta, and an env split over two devices."""

import csv
import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import numpy as np
import pytest
from conftest import QUIET, TINY, compose_config
from omegaconf import open_dict

from susacer_jax import sweep
from susacer_jax.algos import sac
from susacer_jax.config import ConfigError
from susacer_jax.run import checkpoint
from susacer_jax.run.loop import train
from susacer_jax.run.plan import build_agent, make_env, plan_run

REPO = Path(__file__).resolve().parents[1]
NOISE_FIELDS = ("noise_beta", "noise_length", "noise_fmin")


def _config(*overrides: str, unset: bool = False):
    """The TINY config with ``overrides``; ``unset``: without the noise fields (a config from before them)."""
    cfg = compose_config(*TINY, *overrides)
    if unset:
        with open_dict(cfg):
            for field in NOISE_FIELDS:
                del cfg.algo[field]
        assert not set(NOISE_FIELDS) & set(cfg.algo)
    return cfg

# ---------------------------------------------------------------------------------------------------------------
# the config
# ---------------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "override, message",
    [
        ("algo.noise_beta=-1", "algo.noise_beta=-1 must be >= 0"),
        ("algo.noise_beta=pink", "algo.noise_beta='pink' must be a number"),
        ("algo.noise_beta=nan", "algo.noise_beta=nan must be finite"),
        ("algo.noise_length=1", "algo.noise_length=1 must be >= 2"),
        ("algo.noise_length=2.5", "algo.noise_length=2.5 must be an integer"),
        ("algo.noise_fmin=0.7", "algo.noise_fmin=0.7 must be <= 0.5"),
    ],
)
@pytest.mark.parametrize("algo", ["sac", "sussac"])
def test_bad_noise_settings_stop_with_one_line_naming_the_field(algo, override, message):
    with pytest.raises(ConfigError) as info:
        plan_run(compose_config(*TINY, f"algo={algo}", "algo.noise_beta=1", override))
    assert str(info.value) == message


def test_noise_length_defaults_to_the_episode_length_the_env_has():
    """null: env.episode_length env steps, k times that at env.time_scale=k (the env's episodes are k times longer
    in steps); an explicit T is taken as given; white noise keeps SacConfig's defaults whatever the fields say."""
    def planned(*extra, unset=False):
        return plan_run(_config("algo=sussac", *extra, unset=unset)).algo

    pink = planned("algo.noise_beta=1")
    assert (pink.noise_beta, pink.noise_length, pink.noise_fmin) == (1.0, 100, 0.0)
    assert planned("algo.noise_beta=1", "env.time_scale=3").noise_length == 300
    cfg = compose_config(*TINY, "algo=sussac", "algo.noise_beta=1", "env.time_scale=3")
    assert make_env(cfg, 4).episode_length == 300  # what the planner's default follows
    red = planned("algo.noise_beta=2", "algo.noise_length=50", "algo.noise_fmin=0.1")
    assert (red.noise_beta, red.noise_length, red.noise_fmin) == (2.0, 50, 0.1)
    white = planned("algo.noise_length=50", "algo.noise_fmin=0.1")
    assert white == planned() == planned(unset=True)
    assert (white.noise_beta, white.noise_length, white.noise_fmin) == (0.0, None, 0.0)


# ---------------------------------------------------------------------------------------------------------------
# the noise a SAC agent collects with
# ---------------------------------------------------------------------------------------------------------------

STEPS, ENVS = 200, 8


def _collect(monkeypatch, *overrides: str, unset: bool = False):
    """STEPS collection steps of SAC (ENVS envs, inverted pendulum, episodes of at most 50 steps) under jit: per step
    the noise the policy's tanh-Gaussian draw received [ENVS, A], whether the step began an episode [ENVS], the
    coloured state after it (or None), and the stored actions; and the state at the start."""
    cfg = _config("algo=sac", f"num_envs={ENVS}", "env.episode_length=50", *overrides, unset=unset)
    plan = plan_run(cfg)
    agent = build_agent(plan, make_env(cfg, plan.num_envs))
    seen = []
    real = sac.tanh_gaussian

    def spy(noise, mean, log_std):  # the policy's draw: record its noise (a tracer of the scan body's trace)
        seen.append(noise)
        return real(noise, mean, log_std)

    monkeypatch.setattr(sac, "tanh_gaussian", spy)

    def body(state, _):
        seen.clear()
        start = state.sustain.episode_start
        state, _ = agent.collect_step(state)
        return state, (seen[0], start, sac.exploration_of(state))

    state = jax.jit(agent.init)(jax.random.key(3), plan.hyper)
    final, (noise, starts, exploration) = jax.jit(lambda s: jax.lax.scan(body, s, None, length=STEPS))(state)
    actions = np.asarray(final.replay.data.action[:STEPS])
    return state, np.asarray(noise, np.float64), np.asarray(starts), exploration, actions


def _lag1(noise: np.ndarray, starts: np.ndarray) -> tuple[float, int]:
    """Lag-1 correlation, sum x_t x_{t+1} / sum x_t^2, over the pairs of steps inside one episode (t + 1 no
    episode start), all envs and action dimensions; and the number n of pairs."""
    inside = ~starts[1:]
    pairs = (noise[1:] * noise[:-1])[inside]
    return float(pairs.sum() / (noise[:-1][inside] ** 2).sum()), pairs.size


def test_pink_noise_is_correlated_white_is_not_and_each_episode_starts_a_sequence(monkeypatch):
    """200 steps of 8 envs. White (noise_beta 0): the lag-1 correlation of the policy's noise is 0 within 4 / sqrt(n)
    (its std is 1 / sqrt(n) for independent normals; n about 1600 pairs). Pink (noise_beta 1, T = 50): far above it
    (the generator's own test measures about 0.6 at T = 160; inside short inverted-pendulum episodes the pairs sit
    at a sequence's start, where pink noise is as correlated). Every episode start reads step 0 of a fresh sequence,
    and every other step the next step of the env's current one."""
    _, white, white_starts, exploration, _ = _collect(monkeypatch)
    assert exploration is None  # white: the plain path
    lag, n = _lag1(white, white_starts)
    assert n > 500 and abs(lag) < 4.0 / math.sqrt(n), (lag, n)

    state, pink, starts, exploration, _ = _collect(monkeypatch, "algo.noise_beta=1")
    lag_pink, n = _lag1(pink, starts)
    assert lag_pink > 0.4 > 3 * 4.0 / math.sqrt(n), (lag_pink, n)  # 0.57 measured; the white bound is 0.11
    assert starts[0].all() and starts[1:].sum() >= 2 * ENVS  # several episodes per env (the pole falls)
    sequences, index = np.asarray(exploration.sequences), np.asarray(exploration.index)  # after each step
    assert type(state) is sac.ColouredTrainState and state.exploration.sequences.shape == (ENVS, 50, 1)
    assert sequences.shape == (STEPS, ENVS, 50, 1)
    steps, envs = np.nonzero(starts)
    np.testing.assert_array_equal(index[steps, envs], 1)  # a start reads step 0 of its sequence
    np.testing.assert_array_equal(pink[steps, envs], sequences[steps, envs, 0])
    later = steps > 0
    fresh = np.abs(sequences[steps[later], envs[later]] - sequences[steps[later] - 1, envs[later]]).max(axis=(1, 2))
    assert (fresh > 0).all()  # ... of a new one
    inside_steps, inside_envs = np.nonzero(~starts)
    np.testing.assert_array_equal(index[inside_steps, inside_envs], index[inside_steps - 1, inside_envs] + 1)
    np.testing.assert_array_equal(
        pink[inside_steps, inside_envs],
        sequences[inside_steps, inside_envs, index[inside_steps, inside_envs] - 1],
    )
    assert np.abs(pink).max() < 6 and 0.5 < np.mean(pink**2) < 2  # about unit variance per step


def test_white_noise_takes_the_path_without_the_option(monkeypatch):
    """noise_beta = 0 and a config without the noise fields: the plain TrainState (no noise field, so checkpoints
    written before the option existed still resume), the same key and the same actions from the same seed."""
    start, _, _, exploration, actions = _collect(monkeypatch, "algo.noise_beta=0")
    assert type(start) is sac.TrainState and sac.exploration_of(start) is None and exploration is None
    unset_start, _, _, _, unset = _collect(monkeypatch, unset=True)
    np.testing.assert_array_equal(actions, unset)
    np.testing.assert_array_equal(np.asarray(jax.random.key_data(start.key)),
                                  np.asarray(jax.random.key_data(unset_start.key)))
    _, _, _, _, pink = _collect(monkeypatch, "algo.noise_beta=1")
    assert not np.array_equal(actions, pink)


# ---------------------------------------------------------------------------------------------------------------
# runs
# ---------------------------------------------------------------------------------------------------------------


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _finite(rows: list[dict], skip=("step",)) -> bool:
    return all(math.isfinite(float(v)) for row in rows for k, v in row.items() if k not in skip and v != "")


RUNS = {"sac": ["algo=sac"], "sussac": ["algo=sussac", "algo.e0=3", "algo.te=1000"]}
TIMING = {"wall_s", "train_s"}  # wall-clock columns of metrics.csv


@pytest.fixture(scope="module")
def pink_sac(tmp_path_factory) -> Path:
    """A tiny pink-noise SAC run, 1200 steps (evaluations at 0, 400, 800, 1200, a checkpoint at each)."""
    folder = tmp_path_factory.mktemp("pink") / "sac"
    summary = train(compose_config(*TINY, *RUNS["sac"], "algo.noise_beta=1"), folder, log=QUIET)
    assert summary["env_steps"] == 1200
    return folder


def _check_run(folder: Path) -> None:
    metrics, evaluations = _rows(folder / "metrics.csv"), _rows(folder / "evaluations.csv")
    assert len(metrics) == 3 and len(evaluations) == 4
    assert _finite(metrics) and _finite(evaluations)
    assert all(float(r["critic_loss"]) > 0 for r in metrics)
    assert json.loads((folder / "summary.json").read_text())["updates"] > 0


def test_a_tiny_pink_noise_sac_run_trains_with_finite_metrics(pink_sac):
    _check_run(pink_sac)


def test_a_tiny_pink_noise_sussac_run_trains_with_finite_metrics(tmp_path):
    train(compose_config(*TINY, *RUNS["sussac"], "algo.noise_beta=1", "checkpoint.every=0"), tmp_path, log=QUIET)
    _check_run(tmp_path)
    # it sustains (E_t from 3 to 1 over the first 1000 steps; white SusSAC's golden run: 0.53, 0.65, 0.92)
    assert float(_rows(tmp_path / "metrics.csv")[0]["new_action_fraction"]) < 0.75


def test_a_pink_noise_run_resumes_to_the_same_evaluations(pink_sac, tmp_path):
    """The noise state is part of the checkpoint: 800 steps, resumed to 1200, equal the uninterrupted run."""
    task = [f"resume={tmp_path}", "total_timesteps=1200"]
    train(compose_config(*TINY, *RUNS["sac"], "algo.noise_beta=1", "total_timesteps=800"), tmp_path, log=QUIET)
    train(checkpoint.resume_config(tmp_path, task, compose_config(*TINY, *task)), tmp_path, log=QUIET)
    assert (tmp_path / "evaluations.csv").read_text() == (pink_sac / "evaluations.csv").read_text()
    for ours, theirs in zip(_rows(tmp_path / "metrics.csv"), _rows(pink_sac / "metrics.csv"), strict=True):
        assert {k: v for k, v in ours.items() if k not in TIMING} == {k: v for k, v in theirs.items()
                                                                      if k not in TIMING}


def test_a_sweep_over_noise_beta_runs_each_colour_as_its_own_program(tmp_path):
    """noise_beta is static: a sweep algo.noise_beta=0,1 runs two programs, each point as its single run would."""
    short = [*TINY, "algo=sac", "total_timesteps=400", "algo.learning_starts=200", "checkpoint.every=0"]
    cfgs = [compose_config(*short, f"algo.noise_beta={beta}") for beta in (0, 1)]
    dirs = [tmp_path / "grid" / str(i) for i in range(2)]
    logs = []
    summaries = sweep.run_sweep(cfgs, dirs, log=logs.append)
    assert logs[0].startswith("sweep | 2 points as 2 separate programs") and "algo.noise_beta" in logs[0], logs[0]
    assert [s["status"] for s in summaries] == ["completed", "completed"]
    for folder in dirs:
        assert _finite(_rows(folder / "metrics.csv")) and _finite(_rows(folder / "evaluations.csv"))
    returns = [_rows(folder / "evaluations.csv")[-1]["return_mean"] for folder in dirs]
    assert returns[0] != returns[1] or _rows(dirs[0] / "metrics.csv") != _rows(dirs[1] / "metrics.csv")


# ---------------------------------------------------------------------------------------------------------------
# a split env
# ---------------------------------------------------------------------------------------------------------------

SPLIT_SCRIPT = textwrap.dedent("""
    import json
    import jax, numpy as np
    import envs
    from susacer_jax.algos import sac
    assert len(jax.devices()) == 2
    config = sac.SacConfig(hidden_sizes=(16,), batch_size=16, capacity_per_env=64, learning_starts=0, hold_limit=3,
                           noise_beta=1.0)
    hyper = sac.make_hyper(e0=3.0, te=1e5, actor_lr=3e-4, critic_lr=3e-4, alpha_lr=3e-4, tau=0.005, gamma=0.99,
                           reward_scale=1.0)
    out, results = {}, {}
    for spread in (True, False):
        env = envs.make("hopper", "generalized", num_envs=4, episode_length=7, spread=spread)
        agent = sac.make_sac(env, config)
        state = jax.jit(agent.init)(jax.random.PRNGKey(0), hyper)
        state, _ = jax.jit(lambda s: jax.lax.scan(lambda s, _: agent.collect_step(s), s, None, length=30))(state)
        results[spread] = (state.replay.data, state.env_state.obs, state.sustain, state.exploration)
        out[f"devices_{spread}"] = env.devices
        out[f"length_{spread}"] = agent.noise_length
        if spread:
            state, metrics = jax.jit(lambda s: agent.train_chunk(s, 2))(state)
            out["chunk_finite"] = bool(np.all([np.all(np.isfinite(np.asarray(x))) for x in jax.tree.leaves(metrics)]))
            out["updates"] = int(state.updates)
    out["max_relative_difference"] = max(
        float(np.max(np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64)) / np.maximum(1.0, np.abs(b))))
        for a, b in zip(jax.tree.leaves(results[True]), jax.tree.leaves(results[False])))
    print(json.dumps(out))
""")


def test_pink_sussac_on_an_env_split_over_two_devices_collects_as_on_one():
    """Two forced CPU devices, hopper, 4 envs, episodes of at most 7 steps (T = 7), 30 SusSAC collection steps with
    pink noise: the whole [N, T, A] noise state is advanced outside the per-device acting function and each device
    takes its rows, so the buffer, observations, sustain and noise states equal one device's (tolerance 1e-4
    relative, as tests/test_sharding.py's collection test); then a chunk of 2 cycles with updates runs, finite."""
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    done = subprocess.run([sys.executable, "-c", SPLIT_SCRIPT], cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["devices_True"] == 2 and out["devices_False"] == 1, out
    assert out["length_True"] == out["length_False"] == 7, out
    assert out["max_relative_difference"] <= 1e-4, out
    assert out["chunk_finite"] and out["updates"] == 2, out
