"""env.time_scale=k on every backend: the same task at a k times finer control step (docs/algorithm.md, "Finer
control"). A held action over k finer steps must integrate the same physics as one original step; where the
integrator step had to shrink, against a reference built here by hand with that integrator step (contact-rich
trajectories separate from the original one as soon as the integrator step changes, so that comparison has no
tolerance worth testing: docs/algorithm.md gives the measured gap)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs import host_env

K = 3
STEPS = 12  # original control steps compared


@pytest.mark.parametrize(
    ("substeps", "step", "k", "expected"),
    [
        (4, 0.002, 1, (4, 0.002)),
        (4, 0.002, 2, (2, 0.002)),  # divides: the integrator untouched
        (4, 0.002, 4, (1, 0.002)),
        (4, 0.002, 3, (2, 0.008 / 6)),  # ceil(4/3) = 2 steps of 0.008 s / (3 * 2)
        (16, 0.003125, 3, (6, 0.05 / 18)),
        (5, 0.01, 10, (1, 0.005)),
        (1, 0.0165, 10, (1, 0.00165)),
    ],
)
def test_finer_physics_splits_the_control_step(substeps, step, k, expected):
    frames, integrator_step = host_env.finer_physics(substeps, step, k)
    assert frames == expected[0]
    assert integrator_step == pytest.approx(expected[1], rel=1e-12)
    assert integrator_step <= step  # never a longer integrator step
    assert frames * integrator_step * k == pytest.approx(substeps * step, rel=1e-12)  # the same simulated time


def _actions(action_size: int) -> np.ndarray:
    return np.random.default_rng(0).uniform(-1, 1, (STEPS, 1, action_size)).astype(np.float32)


@pytest.mark.parametrize("backend", [
    "spring",
    pytest.param("positional", marks=pytest.mark.slow),  # each Brax pipeline compiles for a minute or more
    pytest.param("generalized", marks=pytest.mark.slow),
    pytest.param("mjx", marks=pytest.mark.slow),
])
def test_brax_hopper_finer_step_is_the_same_physics(backend):
    """k = 3 on Brax's hopper (4 pipeline steps per control step on every pipeline, which 3 does not divide): three
    finer steps of a held action equal one step of the original control period integrated with 6 steps of dt / 6,
    built here from Brax directly; the three rewards, each divided by 3, sum to that step's reward."""
    from brax import envs as brax_envs

    fine = envs.make("hopper", backend, 1, 1000, time_scale=K)
    original = envs.make("hopper", backend, 1, 1000)
    assert fine.dt == pytest.approx(original.dt / K, rel=1e-6)
    assert fine.episode_length == 1000 * K and fine.time_scale == K

    reference = brax_envs.get_environment("hopper", backend=backend, n_frames=6)
    reference.sys = reference.sys.tree_replace({"opt.timestep": float(original.dt) / 6})
    reference_step = jax.jit(jax.vmap(reference.step))
    fine_step = jax.jit(fine.step)

    state = fine.reset(jax.random.PRNGKey(0))
    physics = state.physics
    compared = 0
    for action in _actions(fine.action_size):
        action = jnp.asarray(action)
        rewards, ended = [], False
        for _ in range(K):
            state, result = fine_step(state, action)
            rewards.append(float(result.reward[0]))
            ended = ended or bool(result.terminated[0] | result.truncated[0])
        physics = reference_step(physics, action)
        if ended or bool(physics.done[0]):
            break
        np.testing.assert_allclose(result.final_obs, physics.obs, rtol=1e-4, atol=1e-4)
        assert sum(rewards) == pytest.approx(float(physics.reward[0]), rel=1e-4, abs=1e-4)
        compared += 1
    assert compared >= STEPS // 2  # the hopper must not fall at once: then nothing was compared


def test_brax_divisible_time_scale_keeps_the_integrator():
    from envs.brax_env import load_brax_env

    original = load_brax_env("hopper", "spring")
    halved = load_brax_env("hopper", "spring", 2)
    assert halved._n_frames * 2 == original._n_frames
    assert float(halved.sys.opt.timestep) == float(original.sys.opt.timestep)


def _pybullet_reference(env):
    """Hopper's PyBullet scene with the original control step integrated in 6 steps of dt / 6 (by hand)."""
    from pybullet_envs_gymnasium.scene_stadium import SinglePlayerStadiumScene

    def scene(bullet_client):
        made = SinglePlayerStadiumScene(bullet_client, gravity=9.8, timestep=0.0165 / 6, frame_skip=6)
        env.unwrapped.stadium_scene = made
        return made

    env.unwrapped.create_single_player_scene = scene


def _mujoco_reference(env):
    env.unwrapped.model.opt.timestep = 0.008 / 6  # Hopper-v5: 4 steps of 0.002 s


HOSTS = {
    # backend: (Gymnasium id, make kwargs of the reference, its set-up, observation entries compared)
    # PyBullet's last hopper entry is the foot's contact flag, read from the last substep's contact points: at
    # another substep count it may flip while the bodies' states agree.
    "pybullet": ("HopperBulletEnv-v0", {}, _pybullet_reference, slice(0, -1)),
    "mujoco": ("Hopper-v5", {"frame_skip": 6}, _mujoco_reference, slice(None)),
}


@pytest.mark.parametrize("backend", sorted(HOSTS))
def test_host_finer_step_is_the_same_physics(backend):
    """k = 3 on the host hopper (4 substeps per control step): three finer steps of a held action equal one step
    of the original period integrated with 6 substeps of dt / 6, built here through the simulator's own API;
    summed rewards / 3 equal that step's reward (PyBullet: the progress and alive parts, which integrate exactly;
    its electricity and joint-limit costs sample joint speeds at each step's end, a finer sample at k = 3)."""
    gym = host_env._import_gymnasium()
    env_id, make_kwargs, set_up, entries = HOSTS[backend]
    group = host_env._EnvGroup(env_id, 1, 1000 * K, {}, time_scale=K)
    reference = gym.make(env_id, max_episode_steps=1000, disable_env_checker=True, **make_kwargs)
    set_up(reference)
    reference.reset(seed=0)
    original_dt = 0.0165 if backend == "pybullet" else 0.008
    assert group.dt == pytest.approx(original_dt / K, rel=1e-9)

    seed = 7
    group.reset(np.array([seed]), np.empty((1, group.obs_size), np.float32))
    reference.reset(seed=seed)
    d = group.obs_size
    row = np.empty((1, host_env.row_size(group.spec())), np.float32)
    compared = 0
    for action in _actions(group.action_size):
        rewards, parts, ended = [], [], False
        for _ in range(K):
            group.step(action, row)
            rewards.append(float(row[0, 2 * d]))
            parts.append(row[0, 2 * d + 3:].copy())
            ended = ended or bool(row[0, 2 * d + 1] or row[0, 2 * d + 2])
        obs, reward, terminated, truncated, _ = reference.step(action[0])
        if ended or terminated or truncated:
            break
        np.testing.assert_allclose(row[0, d:2 * d][entries], obs[entries], rtol=1e-5, atol=1e-5)
        if backend == "pybullet":
            alive, progress = (host_env.PYBULLET_REWARD_PARTS.index(p) for p in ("alive", "progress"))
            fine_parts = np.sum(parts, axis=0) / K
            own = reference.unwrapped.rewards
            assert fine_parts[alive] == pytest.approx(own[alive], abs=1e-6)
            assert fine_parts[progress] == pytest.approx(own[progress], rel=1e-4, abs=1e-4)
            assert sum(rewards) == pytest.approx(float(np.sum(fine_parts)), rel=1e-5, abs=1e-5)
        else:
            assert sum(rewards) == pytest.approx(reward, rel=1e-5, abs=1e-5)
        compared += 1
    group.close()
    assert compared >= STEPS // 2  # the hopper must not fall at once: then nothing was compared


@pytest.mark.parametrize("backend", sorted(HOSTS))
def test_host_divisible_time_scale_keeps_the_integrator(backend):
    env_id = HOSTS[backend][0]
    group = host_env._EnvGroup(env_id, 1, 2000, {}, time_scale=2)
    unwrapped = group.envs[0].unwrapped
    if backend == "pybullet":
        assert (unwrapped.scene.frame_skip, unwrapped.scene.timestep) == (2, 0.0165 / 4)
    else:
        assert (unwrapped.frame_skip, float(unwrapped.model.opt.timestep)) == (2, 0.002)
    group.close()


def test_make_scales_episode_length_and_dt_on_a_host_env():
    """An episode keeps its simulated length: episode_length=2 at k = 3 truncates after 6 env steps."""
    venv = envs.make("hopper", "pybullet", 1, episode_length=2, time_scale=K)
    try:
        assert venv.episode_length == 6 and venv.time_scale == K
        assert venv.dt == pytest.approx(0.0165 / K)
        state = venv.reset(jax.random.PRNGKey(0))
        ended_at = []
        for t in range(6):
            state, result = venv.step(state, jnp.zeros((1, venv.action_size)))
            if bool(result.terminated[0] | result.truncated[0]):
                ended_at.append(t + 1)
        assert ended_at == [6] and bool(result.truncated[0])
    finally:
        envs.host_vec_env.host_env_of(venv).close()


@pytest.mark.parametrize("bad", [0, -1, 2.5, True, "3"])
def test_bad_time_scale_is_one_line_naming_the_field(bad):
    with pytest.raises(ValueError, match=r"^env\.time_scale=") as error:
        envs.make("hopper", "spring", 1, 1000, time_scale=bad)
    assert "\n" not in str(error.value)


def test_a_simulator_whose_step_cannot_be_split_is_refused():
    from envs.host_vec_env import make_gym_vec_env

    with pytest.raises(ValueError, match=r"^env\.time_scale=2: Pendulum-v1 is neither a PyBullet nor a MuJoCo env"):
        make_gym_vec_env("Pendulum-v1", 1, 200, time_scale=2)
