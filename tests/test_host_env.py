"""Tests of the host backend (envs/host_env.py): real PyBullet envs behind io_callback, tiny budgets.

Each test builds its own small host env and closes it; worker start-up costs ~0.5 s, a jitted step ~1 s to
compile, so the file stays well under a minute on 2 cores.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import psutil
import pytest
import yaml

from envs import host_env, host_vec_env
from envs.host_env import HostEnvError

REPO = Path(__file__).resolve().parents[1]


def children_pids() -> set[int]:
    return {p.pid for p in psutil.Process().children(recursive=True)}


def worker_pids() -> set[int]:
    """This process's host-env workers (their command line boots host_env.py); other children, which another test
    of the same pytest worker may start or leave behind meanwhile, are not counted."""
    pids = set()
    for child in psutil.Process().children(recursive=True):
        try:
            if any("_susacer_host_env_worker" in part for part in child.cmdline()):
                pids.add(child.pid)
        except psutil.Error:  # gone, or a zombie: not a running worker
            pass
    return pids


def assert_gone(pids: list[int]) -> None:
    assert pids
    alive = [pid for pid in pids if psutil.pid_exists(pid) and psutil.Process(pid).status() != psutil.STATUS_ZOMBIE]
    assert not alive, f"worker processes still alive: {alive}"
    assert not set(pids) & children_pids()


def scan_steps(venv, state, actions):
    """Jitted lax.scan of venv.step over actions [T, n, act]; returns (state, stacked StepResults)."""
    return jax.jit(lambda s, xs: jax.lax.scan(venv.step, s, xs))(state, actions)


def random_actions(venv, steps: int, seed: int = 0, scale: float = 1.0) -> jax.Array:
    rng = np.random.default_rng(seed)
    return jnp.asarray(scale * rng.uniform(-1, 1, (steps, venv.num_envs, venv.action_size)), jnp.float32)


@pytest.fixture
def make():
    """Builds host VecEnvs and closes them all after the test, whatever happens."""
    made = []

    def _make(*args, **kwargs):
        venv = host_vec_env.make_host_vec_env(*args, **kwargs)
        made.append(host_vec_env.host_env_of(venv))
        return venv

    yield _make
    for host in made:
        host.close()


@pytest.mark.parametrize(
    ("call", "field"),
    [
        (lambda: host_vec_env.make_host_vec_env("foo", "pybullet", 1), "name"),
        (lambda: host_vec_env.make_host_vec_env("hopper", "brax", 1), "backend"),
        (lambda: host_vec_env.make_host_vec_env("hopper", "pybullet", 0), "num_envs"),
        (lambda: host_vec_env.make_host_vec_env("hopper", "pybullet", 2.0), "num_envs"),
        (lambda: host_vec_env.make_host_vec_env("hopper", "mujoco", 1, episode_length=0), "episode_length"),
        (lambda: host_vec_env.make_gym_vec_env("NoSuchEnv-v9", 1), "env_id"),
        (lambda: host_vec_env.make_gym_vec_env("HopperBulletEnv-v0", 2, num_workers=-1), "num_workers"),
    ],
)
def test_bad_input_is_one_line_value_error_and_starts_nothing(call, field):
    before = worker_pids()
    with pytest.raises(ValueError) as error:
        call()
    message = str(error.value)
    assert "\n" not in message
    assert message.startswith(f"env.{field}=")
    # No new worker: one that an earlier test of this pytest worker closed may still be exiting, so `before` can
    # hold a pid that is gone by now.
    assert worker_pids() <= before


def test_backend_tables():
    assert host_env.HOST_BACKENDS == ("pybullet", "mujoco")
    assert host_env.PYBULLET_IDS["hopper"] == "HopperBulletEnv-v0"
    assert host_env.MUJOCO_IDS["walker2d"] == "Walker2d-v5"
    assert set(host_env.PYBULLET_IDS) == set(host_env.MUJOCO_IDS)


@pytest.mark.parametrize(
    ("name", "obs_size", "action_size"),
    [("hopper", 15, 3), ("halfcheetah", 26, 6), ("walker2d", 22, 6), ("ant", 28, 8)],  # PyBullet's own sizes
)
def test_pybullet_dimensions_match_the_released_code(make, name, obs_size, action_size):
    venv = make(name, "pybullet", 1)
    assert (venv.obs_size, venv.action_size) == (obs_size, action_size)
    assert (venv.action_low, venv.action_high) == (-1.0, 1.0)
    assert venv.dt == pytest.approx(0.0165)
    assert (venv.name, venv.backend, venv.episode_length) == (name, "pybullet", 1000)


def test_shapes_dtypes_and_jit_scan_matches_eager_steps(make):
    venv = make("hopper", "pybullet", 2, episode_length=1000)  # default layout: a worker (+ this process)
    host = host_vec_env.host_env_of(venv)
    assert host.num_workers >= 1 or len(os.sched_getaffinity(0)) == 1
    key = jax.random.PRNGKey(3)
    actions = random_actions(venv, 8, scale=2.0)  # beyond the bounds: passed to the env as they are

    state = venv.reset(key)
    assert state.obs.shape == (2, 15) and state.obs.dtype == jnp.float32
    assert state.physics.shape == (2, 2) and state.physics.dtype == jnp.int32
    assert state.episode_step.shape == (2,) and state.key.shape[0] == 2
    eager = []
    for action in actions:
        state, result = venv.step(state, action)
        eager.append(result)
    assert result.obs.shape == result.final_obs.shape == (2, 15)
    assert result.obs.dtype == result.final_obs.dtype == result.reward.dtype == jnp.float32
    assert result.reward.shape == result.terminated.shape == result.truncated.shape == (2,)
    assert result.terminated.dtype == result.truncated.dtype == jnp.bool_
    eager = jax.tree.map(lambda *xs: np.stack(xs), *eager)

    state = jax.jit(venv.reset)(key)
    state, scanned = scan_steps(venv, state, actions)
    for field in eager._fields:  # info is a dict of arrays: compared leaf by leaf
        jax.tree.map(lambda a, b, f=field: np.testing.assert_array_equal(a, b, err_msg=f), getattr(scanned, field),
                     getattr(eager, field))
    assert int(state.physics[0, 1]) == len(actions)


def test_halfcheetah_ends_only_by_truncation(make):
    venv = make("halfcheetah", "pybullet", 2, episode_length=20)
    state = jax.jit(venv.reset)(jax.random.PRNGKey(0))
    state, r = scan_steps(venv, state, random_actions(venv, 21))
    terminated, truncated = np.asarray(r.terminated), np.asarray(r.truncated)
    assert not terminated.any()
    assert truncated[19].all() and not truncated[:19].any() and not truncated[20].any()
    np.testing.assert_array_equal(r.final_obs[:19], r.obs[:19])  # no episode ended: obs is the reached one
    assert (np.abs(r.final_obs[19] - r.obs[19]).max(axis=1) > 1e-3).all()  # obs is the reset one
    np.testing.assert_array_equal(state.episode_step, [1, 1])


def test_hopper_terminates_on_falling_and_keeps_the_final_obs(make):
    venv = make("hopper", "pybullet", 1)
    state = jax.jit(venv.reset)(jax.random.PRNGKey(0))
    # PyBullet clips the torque of -10 to -1 itself, which makes the hopper fall within a few steps.
    state, r = scan_steps(venv, state, jnp.full((40, 1, 3), -10.0))
    terminated, truncated = np.asarray(r.terminated[:, 0]), np.asarray(r.truncated[:, 0])
    assert terminated.any() and not truncated.any()
    end = int(np.argmax(terminated))
    assert end < 30
    np.testing.assert_array_equal(r.final_obs[:end], r.obs[:end])
    assert np.abs(r.final_obs[end] - r.obs[end]).max() > 1e-3  # final obs kept, obs is the next episode's
    assert float(r.obs[end, 0, 2]) == 1.0  # a fresh PyBullet episode starts at its initial height feature


def test_out_of_range_actions_reach_the_env_as_they_are(make):
    """The adapter passes actions unclipped: its rewards for -10 are the env's own for -10 (PyBullet charges its
    electricity cost on the action given), not those for -1, although the motion is the same (it clips the
    torque)."""
    venv = make("hopper", "pybullet", 1)
    key = jax.random.PRNGKey(0)
    _, r = scan_steps(venv, jax.jit(venv.reset)(key), jnp.full((5, 1, 3), -10.0))
    _, r_in_range = scan_steps(venv, jax.jit(venv.reset)(key), jnp.full((5, 1, 3), -1.0))
    np.testing.assert_array_equal(r_in_range.final_obs, r.final_obs)
    assert (np.asarray(r.reward) < np.asarray(r_in_range.reward) - 1e-3).all()

    # The env's own rewards, the adapter's seeding done by hand (host_env: one reset with seed 0, then seed s + i).
    gym = host_env._import_gymnasium()
    env = gym.make(host_env.PYBULLET_IDS["hopper"], max_episode_steps=1000, disable_env_checker=True)
    seed = int(jax.random.bits(jax.random.split(key)[0], (), jnp.uint32))
    env.reset(seed=0)
    env.reset(seed=seed)
    own = [env.step(np.full(3, -10.0, np.float32))[1] for _ in range(5)]
    env.close()
    np.testing.assert_allclose(np.asarray(r.reward[:, 0]), np.asarray(own, np.float32), rtol=0, atol=1e-6)


def test_same_key_same_observations_and_sub_env_seeds(make):
    key = jax.random.PRNGKey(7)
    one = make("hopper", "pybullet", 1)  # in this process
    two = make("hopper", "pybullet", 2, num_workers=2)  # both in worker processes
    actions = random_actions(two, 30, seed=1)

    def rollout(venv, acts):
        state = jax.jit(venv.reset)(key)
        _, r = scan_steps(venv, state, acts)
        return np.concatenate([np.asarray(state.obs)[None], np.asarray(r.obs)])

    first, again = rollout(two, actions), rollout(two, actions)
    np.testing.assert_array_equal(first, again)
    # Sub-env 0 gets the same seed s whatever num_envs is, sub-env 1 gets s + 1.
    np.testing.assert_array_equal(rollout(one, actions[:, :1]), first[:, :1])
    assert not np.array_equal(first[:, 0], first[:, 1])
    other = jax.jit(two.reset)(jax.random.PRNGKey(8))
    assert not np.array_equal(np.asarray(other.obs), first[0])


def test_stale_state_raises_and_reset_recovers(make):
    venv = make("hopper", "pybullet", 1)
    step = jax.jit(venv.step)
    action = jnp.zeros((1, 3))
    s0 = venv.reset(jax.random.PRNGKey(0))
    s1, _ = step(s0, action)
    with pytest.raises(Exception, match="stale EnvState"):
        jax.block_until_ready(step(s0, action))
    s2, _ = step(s1, action)  # the host is still consistent with the latest state
    # raw_step: a plain host step (benchmarks), returning the physics tag to go on with.
    tag = venv.host.raw_step(np.asarray(s2.physics), np.zeros((1, 3), np.float32))
    assert tag[0, 1] == 3
    s3, _ = step(s2._replace(physics=jnp.asarray(tag)), action)
    assert int(s3.physics[0, 1]) == 4
    with pytest.raises(Exception, match="stale EnvState"):
        jax.block_until_ready(step(s2, action))
    step(venv.reset(jax.random.PRNGKey(0)), action)[0].obs.block_until_ready()


def test_workers_exit_after_close_and_close_all(make):
    a = make("hopper", "pybullet", 3, num_workers=3)
    b = make("halfcheetah", "pybullet", 2, num_workers=2)  # workers on any core count (the default has none on one)
    host_a, host_b = host_vec_env.host_env_of(a), host_vec_env.host_env_of(b)
    pids_a, pids_b = host_a.worker_pids, host_b.worker_pids
    assert len(pids_a) == 3 and set(pids_a) <= children_pids()
    state = a.reset(jax.random.PRNGKey(0))
    host_a.close()
    assert_gone(pids_a)
    with pytest.raises(Exception, match="is closed"):
        jax.block_until_ready(jax.jit(a.step)(state, jnp.zeros((3, 3))))
    host_env.close_all()
    assert host_b.closed
    assert_gone(pids_b)


def test_dead_worker_raises_inside_a_jitted_scan_and_the_rest_shut_down(make):
    venv = make("hopper", "pybullet", 2, num_workers=2)
    host = host_vec_env.host_env_of(venv)
    pids = host.worker_pids
    state = jax.jit(venv.reset)(jax.random.PRNGKey(0))
    psutil.Process(pids[0]).kill()
    t0 = time.perf_counter()
    with pytest.raises(Exception, match=r"worker 0 \(pid \d+\) of host env HopperBulletEnv-v0 died"):
        jax.block_until_ready(scan_steps(venv, state, random_actions(venv, 50)))
    assert time.perf_counter() - t0 < 30  # an error, not a hang
    assert host.closed
    assert_gone(pids)


def test_worker_start_failure_raises_with_its_traceback_and_leaves_no_process():
    before = children_pids()
    # An unknown gym.make argument: each worker's env constructor raises TypeError.
    with pytest.raises(HostEnvError, match=r"(?s)failed to start.*TypeError.*no_such_argument"):
        host_vec_env.make_gym_vec_env("HopperBulletEnv-v0", 2, num_workers=2, make_kwargs={"no_such_argument": 1})
    assert children_pids() <= before


WORKER_SCRIPT = """
import sys, jax, jax.numpy as jnp
from envs import host_env, host_vec_env

if __name__ == "__main__":
    venv = host_vec_env.make_host_vec_env("hopper", "pybullet", 2, num_workers=2)
    print(*host_vec_env.host_env_of(venv).worker_pids, flush=True)
    step = jax.jit(venv.step)
    state = venv.reset(jax.random.PRNGKey(0))
    state, _ = step(state, jnp.zeros((2, 3)))
    print("stepping", flush=True)
    while True:
        state, _ = step(state, jnp.zeros((2, 3)))
"""


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_workers_exit_when_the_parent_is_interrupted_or_killed(tmp_path, sig):
    script = tmp_path / "run.py"
    script.write_text(textwrap.dedent(WORKER_SCRIPT))
    env = {**os.environ, "PYTHONPATH": str(REPO), "JAX_PLATFORMS": "cpu"}
    # A shell's background job (`cmd &`) starts with SIGINT ignored, and a child inherits that; Python then leaves
    # Ctrl-C ignored. The script gets the default disposition back, so the test runs the same in any launcher.
    proc = subprocess.Popen(
        [sys.executable, str(script)], cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        pids = [int(pid) for pid in proc.stdout.readline().split()]
        assert len(pids) == 2, "the script did not start its workers"
        assert proc.stdout.readline().strip() == "stepping"
        proc.send_signal(sig)  # Ctrl-C (atexit closes the workers), or a hard kill (workers see their pipe close)
        proc.wait(30)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(psutil.pid_exists(pid) for pid in pids):
            time.sleep(0.05)
        assert not any(psutil.pid_exists(pid) for pid in pids)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_mujoco_hopper_v5_smoke(make):
    venv = make("hopper", "mujoco", 1)
    assert (venv.obs_size, venv.action_size, venv.backend) == (11, 3, "mujoco")
    assert venv.dt == pytest.approx(0.008)
    state = venv.reset(jax.random.PRNGKey(0))
    state, r = jax.jit(venv.step)(state, jnp.ones((1, 3)))
    assert r.obs.shape == (1, 11) and r.obs.dtype == jnp.float32
    assert np.isfinite(np.asarray(r.reward)).all() and not bool(r.truncated[0])


def test_cli_paper_hopper_then_report(tmp_path):
    # The paper's protocol end to end on the real HopperBulletEnv-v0, cut to a tiny budget: train writes the run
    # folder, report turns it into the table beside the paper's numbers and the learning-curve plot.
    run_dir = tmp_path / "paper_hopper"
    tiny = ["total_timesteps=600", "eval.interval=300", "eval.episodes=1", "env.episode_length=100",
            "algo.learning_starts=200", "algo.batch_size=32", "algo.buffer_size=2000", "algo.hidden_sizes=[16,16]",
            "logger.progress=false"]
    result = subprocess.run(
        [sys.executable, "-m", "susacer_jax.train", "experiment=paper_hopper", *tiny, f"hydra.run.dir={run_dir}"],
        cwd=REPO, capture_output=True, text=True, timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    config = yaml.safe_load((run_dir / "config.yaml").read_text())
    assert (config["env"]["name"], config["env"]["backend"], config["num_envs"]) == ("hopper", "pybullet", 1)
    assert (config["algo"]["e0"], config["algo"]["te"], config["algo"]["updates_per_step"]) == (2, 300000, 1.0)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["env_steps"] == 600 and summary["updates"] == 600 - 200 + 1
    out = tmp_path / "report"
    report = subprocess.run([sys.executable, "-m", "susacer_jax.report", str(run_dir), "--out", str(out)],
                            cwd=REPO, capture_output=True, text=True, timeout=300)
    assert report.returncode == 0, report.stderr[-3000:]
    table = (out / "results.md").read_text()
    # Beside the paper's SusACER final result on Hopper (paper_results.csv: 2551 ± 67 at 3e6 steps).
    assert "| hopper | pybullet | susacer |" in table and "2551 ± 67" in table
    assert "| 600 |" in table and "paper numbers are at 3000000 steps" in table  # cut short: reported where it got
    assert (out / "curves_hopper.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_pybullet_steps_report_the_five_parts_of_their_reward(make):
    venv = make("hopper", "pybullet", 1)
    assert venv.info_names == host_env.PYBULLET_REWARD_PARTS
    _, r = scan_steps(venv, jax.jit(venv.reset)(jax.random.PRNGKey(0)), random_actions(venv, 30, scale=2.0))
    parts = sum(np.asarray(r.info[name], np.float64) for name in venv.info_names)
    np.testing.assert_allclose(parts, np.asarray(r.reward), rtol=1e-5, atol=1e-5)
    assert (np.asarray(r.info["electricity_cost"]) < 0).all()  # charged on every step's (unclipped) action
