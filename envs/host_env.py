"""Host backends: Gymnasium simulators (PyBullet, MuJoCo) on the CPU host, behind `jax.experimental.io_callback`.

    venv = make_host_vec_env("hopper", "pybullet", num_envs=8)
    state = jax.jit(venv.reset)(jax.random.PRNGKey(0))
    state, result = jax.jit(venv.step)(state, action)     # also inside lax.scan: one callback per vector step
    host_env_of(venv).close()                              # or close_all(); atexit does it too

The simulators are stateful objects on the host, so `reset`/`step` are jittable (also inside `lax.scan`,
`while_loop`, `cond`) but not pure: each call advances the host, and they cannot be vmapped (ordered callback).
`EnvState.physics` is only a tag, int32 [num_envs, 2] = (host env instance id, host step counter); `step` checks
it and raises on a stale state (an old state stepped again, another env's state, a restored checkpoint) instead
of silently continuing a different history. A host env cannot branch or rewind; `reset(key)` always works.

Seeding: `reset(key)` draws one uint32 seed s from `key` and resets sub-env i with seed s + i (Gymnasium's
vector-env convention), so sub-envs get distinct seeds, sub-env i sees the same episodes whatever num_envs is,
and a run is reproducible from its key; the auto-resets inside `step` continue each sub-env's seeded RNG.
`EnvState.key` holds [num_envs] keys that the host backend never consumes (kept for the interface).

Episodes: `gym.make(env_id, max_episode_steps=episode_length)` (Gymnasium's TimeLimit), env checker off. Ended
sub-envs are reset by the host in the same step (Gymnasium's AutoresetMode.SAME_STEP semantics, done here):
`obs` is the next episode's first observation, `final_obs` the true final one; `truncated` = the time limit was
hit and the MDP did not terminate. Actions reach the simulator as the policy gave them, unclipped, as they do in
the paper's setup: the env defines what an out-of-range action does (PyBullet's robots clip the torque themselves
but charge their electricity cost on the action given; MuJoCo clamps the control to its range and charges the
control cost on the action given). Observations are returned as float32 (MuJoCo's float64 is cast).
`time_scale` k > 1 shortens each env's control step k times before its first reset (`finer_physics`,
`_refine_control_step`) and divides its rewards by k; `info` (PyBullet's reward parts) stays the env's own.

Processes: one env steps in this process (no IPC). For num_envs > 1 (`default_workers`), the envs are split
evenly over min(num_envs, cores) processes: this one plus worker processes. Per vector step the parent sends
each worker one bytes message (its actions) over a socket, steps its own share meanwhile, and reads one message
back per worker (obs | final_obs | reward, terminated, truncated as float32 rows): no pickling, no per-env
messages, one io_callback per vector step whose single input packs the tag and the action bits (io_callback
pays ~50 us per input array). benchmarks/host_loop.py env measures this against Gymnasium's Sync/AsyncVectorEnv
and other layouts. Workers are fresh interpreters that load this file by path (no JAX import, no re-import of
the parent's __main__, so no `if __name__ == "__main__"` guard is needed), run in their own session (a terminal
Ctrl-C reaches the parent only), and exit when their socket closes (the parent died, even by SIGKILL). They are
shut down by `HostVecEnv.close()` (`host_env_of(venv).close()`), `close_all()`, at interpreter exit, at garbage
collection, and whenever a host call fails (worker error, dead worker, timeout, Ctrl-C mid-step); a closed env
raises HostEnvError, a dead worker raises HostEnvError naming it, a silent one after `timeout_s`.
"""

from __future__ import annotations

import atexit
import contextlib
import itertools
import math
import numbers
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import traceback
import weakref
from collections.abc import Iterator
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

# No JAX here, nor anything of the `envs` package: worker processes load this file by path and need only numpy,
# gymnasium and the simulators, so each starts in a fraction of the time a JAX import takes. The JAX side (the
# VecEnv over a HostVecEnv, with its io_callbacks) is envs/host_vec_env.py.

PYBULLET_IDS: dict[str, str] = {
    "ant": "AntBulletEnv-v0",
    "halfcheetah": "HalfCheetahBulletEnv-v0",
    "hopper": "HopperBulletEnv-v0",
    "walker2d": "Walker2DBulletEnv-v0",
    "inverted_pendulum": "InvertedPendulumBulletEnv-v0",
    "inverted_double_pendulum": "InvertedDoublePendulumBulletEnv-v0",
}

MUJOCO_IDS: dict[str, str] = {
    "ant": "Ant-v5",
    "halfcheetah": "HalfCheetah-v5",
    "hopper": "Hopper-v5",
    "walker2d": "Walker2d-v5",
    "inverted_pendulum": "InvertedPendulum-v5",
    "inverted_double_pendulum": "InvertedDoublePendulum-v5",
}

HOST_BACKENDS = ("pybullet", "mujoco")

# The parts PyBullet's walkers add up to their reward, in the order of their `rewards` list.
PYBULLET_REWARD_PARTS = ("alive", "progress", "electricity_cost", "joints_at_limit_cost", "feet_collision_cost")


def finer_physics(substeps: int, integrator_step: float, time_scale: int) -> tuple[int, float]:
    """How a simulator that integrates ``substeps`` steps of ``integrator_step`` seconds per control step takes a
    control step ``time_scale`` times shorter: (substeps, integrator step) of the finer control step.

    Where ``time_scale`` divides ``substeps`` the integrator is untouched and the control step takes
    ``substeps / time_scale`` of its steps, so a held action integrates exactly as before. Elsewhere the control
    step takes ceil(substeps / time_scale) steps of a shorter integrator step (never a longer one, which could make
    a stiff simulation unstable). Every backend takes its finer control step from here (docs/algorithm.md,
    "Finer control").
    """
    fine = math.ceil(substeps / time_scale)
    if fine * time_scale == substeps:
        return fine, integrator_step
    return fine, integrator_step * substeps / (time_scale * fine)


def row_size(spec: dict[str, Any]) -> int:
    """Floats in one env's reply to a step: obs | final_obs | reward, terminated, truncated | info."""
    return 2 * spec["obs_size"] + 3 + len(spec["info_names"])
_BACKEND_IDS = {"pybullet": PYBULLET_IDS, "mujoco": MUJOCO_IDS}

DEFAULT_TIMEOUT_S = 60.0  # longest a host call may wait for a worker's reply before giving up
STARTUP_TIMEOUT_S = 120.0  # longest a worker may take to import and build its envs

# Worker protocol: every message is one bytes object, a 4-byte header then a raw numpy payload.
_STEP = b"STEP"  # + float32 actions [k, action_size]           -> _OK + float32 [k, row_size(spec)]
_RESET = b"RSET"  # + int64 seeds [k]                            -> _OK + float32 [k, obs_size]
_CLOSE = b"CLOS"  # (no payload, no reply)
_OK = b"OK\0\0"
_ERROR = b"ERR\0"  # + utf-8 traceback


# ---------------------------------------------------------------------------------------------------------------
# Sub-envs, in a worker process or in this one.


def _import_gymnasium() -> Any:
    import gymnasium

    with contextlib.suppress(ImportError):
        import pybullet_envs_gymnasium  # noqa: F401  (registers the *BulletEnv-v0 ids)
    return gymnasium


class _EnvGroup:
    """k Gymnasium envs stepped in turn, with same-step auto-reset, writing into preallocated float32 rows."""

    def __init__(self, env_id: str, num_envs: int, episode_length: int, make_kwargs: dict[str, Any],
                 time_scale: int = 1):
        gym = _import_gymnasium()
        self.envs = [
            gym.make(env_id, max_episode_steps=episode_length, disable_env_checker=True, **make_kwargs)
            for _ in range(num_envs)
        ]
        self.time_scale = time_scale
        if time_scale > 1:
            for env in self.envs:
                _refine_control_step(env, time_scale)
        # One reset before anything else: PyBullet builds its scene (and dt) on the first reset, and every
        # later seeded reset then starts from the same simulator history.
        for env in self.envs:
            env.reset(seed=0)
        env = self.envs[0]
        obs_space, act_space = env.observation_space, env.action_space
        for field, space in (("observation_space", obs_space), ("action_space", act_space)):
            if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
                raise ValueError(f"{env_id}: {field}={space} must be a 1-D gymnasium.spaces.Box")
        self.obs_size = int(obs_space.shape[0])
        self.action_size = int(act_space.shape[0])
        self.action_low = np.asarray(act_space.low, np.float32)
        self.action_high = np.asarray(act_space.high, np.float32)
        unwrapped = env.unwrapped
        dt = getattr(unwrapped, "dt", None)  # MuJoCo envs
        if dt is None and getattr(unwrapped, "scene", None) is not None:  # PyBullet: timestep * frame_skip
            dt = unwrapped.scene.dt
        self.dt = float("nan") if dt is None else float(dt)
        # PyBullet's walkers (hopper, halfcheetah, walker2d, ant) sum their reward from five parts, kept in
        # `rewards` after every step; other envs report none here.
        self.info_names = PYBULLET_REWARD_PARTS if hasattr(unwrapped, "electricity_cost") else ()

    def spec(self) -> dict[str, Any]:
        return {
            "obs_size": self.obs_size,
            "action_size": self.action_size,
            "action_low": self.action_low,
            "action_high": self.action_high,
            "dt": self.dt,
            "info_names": self.info_names,
        }

    def reset(self, seeds: np.ndarray, out: np.ndarray) -> None:
        """seeds: int [k]; out: float32 [k, obs_size]."""
        for i, env in enumerate(self.envs):
            out[i] = env.reset(seed=int(seeds[i]))[0]

    def step(self, actions: np.ndarray, out: np.ndarray) -> None:
        """actions: float32 [k, action_size]; out: float32 [k, row_size] = obs | final_obs | r, term, trunc | info."""
        d = self.obs_size
        for i, env in enumerate(self.envs):
            final_obs, reward, terminated, truncated, _ = env.step(actions[i])
            row = out[i]
            row[d : 2 * d] = final_obs
            # At a k times finer control step each step earns 1/k of its reward, so a return keeps its units.
            row[2 * d] = reward if self.time_scale == 1 else reward / self.time_scale
            row[2 * d + 1] = terminated
            row[2 * d + 2] = truncated and not terminated
            if self.info_names:
                row[2 * d + 3 :] = env.unwrapped.rewards
            row[:d] = env.reset()[0] if (terminated or truncated) else final_obs

    def close(self) -> None:
        for env in self.envs:
            with contextlib.suppress(Exception):
                env.close()


def _refine_control_step(env: Any, time_scale: int) -> None:
    """Makes one Gymnasium env's control step ``time_scale`` times shorter (``finer_physics``), before its first
    reset. PyBullet: the scene's frame_skip and timestep (the scene is built at the first reset). MuJoCo: the env's
    frame_skip and the model's integrator timestep. ``dt`` follows in both."""
    unwrapped = env.unwrapped
    if hasattr(unwrapped, "create_single_player_scene"):
        make_scene = unwrapped.create_single_player_scene

        def finer_scene(bullet_client: Any) -> Any:
            scene = make_scene(bullet_client)
            frames, step = finer_physics(scene.frame_skip, scene.timestep, time_scale)
            scene.frame_skip = scene.cpp_world.frame_skip = frames
            scene.timestep = scene.cpp_world.timestep = step
            scene.dt = step * frames
            scene.cpp_world.clean_everything()  # sends the new fixedTimeStep and numSubSteps to the engine
            return scene

        unwrapped.create_single_player_scene = finer_scene
    elif hasattr(unwrapped, "frame_skip") and hasattr(unwrapped, "model"):
        unwrapped.frame_skip, unwrapped.model.opt.timestep = finer_physics(
            int(unwrapped.frame_skip), float(unwrapped.model.opt.timestep), time_scale)
    else:
        raise unsplittable(env.spec.id, time_scale)


def unsplittable(env_id: str, time_scale: int) -> ValueError:
    """The error for a time_scale > 1 on an env whose control step this module cannot split."""
    return ValueError(f"env.time_scale={time_scale}: {env_id} is neither a PyBullet nor a MuJoCo env, so its control "
                      "step cannot be split (use env.time_scale=1)")


@contextlib.contextmanager
def _quiet_stderr() -> Iterator[None]:
    """fd 2 to /dev/null for a moment (worker processes only: they are single-threaded and their own)."""
    sys.stderr.flush()
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


def _worker_main(fd: int) -> None:
    """A worker process: builds k envs, then serves STEP/RESET until CLOSE or until the parent's end closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when we stop
    conn = Connection(fd)
    try:
        try:
            env_id, num_envs, episode_length, make_kwargs, time_scale, sys_path = conn.recv()
            sys.path[:] = sys_path  # so that make_kwargs and custom entry points resolve as in the parent
            with _quiet_stderr():  # PyBullet prints "pybullet build time" there; failures come back as tracebacks
                group = _EnvGroup(env_id, num_envs, episode_length, make_kwargs, time_scale)
        except (EOFError, OSError):
            return
        except BaseException:
            conn.send(("error", traceback.format_exc()))
            return
        conn.send(("ok", group.spec()))
        try:
            _serve(conn, group)
        finally:
            group.close()
    finally:
        conn.close()


def _serve(conn: Connection, group: _EnvGroup) -> None:
    k, d, a = len(group.envs), group.obs_size, group.action_size
    step_out = np.empty((k, row_size(group.spec())), np.float32)
    reset_out = np.empty((k, d), np.float32)
    while True:
        try:
            message = conn.recv_bytes()
        except (EOFError, OSError):  # the parent is gone
            return
        command = message[:4]
        if command == _CLOSE:
            return
        try:
            if command == _STEP:
                group.step(np.frombuffer(message, np.float32, offset=4).reshape(k, a), step_out)
                reply = step_out
            elif command == _RESET:
                group.reset(np.frombuffer(message, np.int64, offset=4), reset_out)
                reply = reset_out
            else:
                raise RuntimeError(f"unknown command {command!r}")
        except Exception:
            conn.send_bytes(_ERROR + traceback.format_exc().encode())
            continue
        conn.send_bytes(_OK + reply.tobytes())


# A worker is a fresh interpreter that loads this file by path (no `envs` package, so no JAX, and no re-import
# of the parent's __main__ as multiprocessing's spawn/forkserver would do) and serves one socket.
_WORKER_BOOT = (
    "import importlib.util, sys\n"
    "spec = importlib.util.spec_from_file_location('_susacer_host_env_worker', sys.argv[1])\n"
    "module = importlib.util.module_from_spec(spec)\n"
    "spec.loader.exec_module(module)\n"
    "module._worker_main(int(sys.argv[2]))\n"
)


def _start_worker_process() -> tuple[subprocess.Popen, Connection]:
    parent_sock, child_sock = socket.socketpair()
    try:
        proc = subprocess.Popen(
            [sys.executable, "-c", _WORKER_BOOT, os.path.abspath(__file__), str(child_sock.fileno())],
            pass_fds=(child_sock.fileno(),),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,  # PyBullet's C code prints "argv[0]=" there; stderr stays
            start_new_session=True,  # Ctrl-C in a terminal reaches the parent only
        )
    except BaseException:
        parent_sock.close()
        raise
    finally:
        child_sock.close()  # the worker holds its own copy; the parent's would hide the worker's death
    return proc, Connection(parent_sock.detach())


# ---------------------------------------------------------------------------------------------------------------
# The host env object (this process).

_REGISTRY: weakref.WeakSet[HostVecEnv] = weakref.WeakSet()
_INSTANCE_IDS = itertools.count(1)


def _shutdown(procs: list[Any], conns: list[Any], local: list[_EnvGroup], timeout_s: float = 5.0) -> None:
    """Stops workers (CLOSE, then SIGTERM, then SIGKILL, each after a wait), reaps them, closes pipes and envs."""
    for conn in conns:
        with contextlib.suppress(Exception):
            conn.send_bytes(_CLOSE)
    for proc in procs:
        for stop, wait_s in ((None, timeout_s), (proc.terminate, 1.0), (proc.kill, 5.0)):
            with contextlib.suppress(Exception):
                if stop is not None:
                    stop()
                proc.wait(wait_s)
            if proc.poll() is not None:
                break
    for conn in conns:
        with contextlib.suppress(Exception):
            conn.close()
    for group in local:
        group.close()
    procs.clear()
    conns.clear()
    local.clear()


class HostEnvError(RuntimeError):
    """A host env is closed, its worker failed or died, or a call used a state it cannot continue."""


class HostVecEnv:
    """num_envs Gymnasium envs on the host: `num_workers` worker processes, plus a share stepped in this process
    when `share_with_host` (always when num_workers == 0). The envs are split as evenly as possible.

    Methods take and return numpy arrays: `host_reset`/`host_step` are what the VecEnv's io_callbacks call,
    `raw_step` is the plain host step for benchmarks. Thread-safe (one lock): JAX may run callbacks on its threads.
    """

    def __init__(
        self,
        env_id: str,
        num_envs: int,
        episode_length: int,
        num_workers: int,
        share_with_host: bool = False,
        make_kwargs: dict[str, Any] | None = None,
        timeout_s: float = DEFAULT_TIMEOUT_S,
        time_scale: int = 1,
    ):
        self.env_id = env_id
        self.num_envs = num_envs
        self.episode_length = episode_length  # env steps (at the finer control step when time_scale > 1)
        self.time_scale = time_scale
        self.num_workers = num_workers = min(num_workers, num_envs)
        self.share_with_host = share_with_host = bool(share_with_host or num_workers == 0)
        if share_with_host and num_workers == num_envs:
            self.num_workers = num_workers = num_envs - 1
        self.timeout_s = timeout_s
        self.instance_id = next(_INSTANCE_IDS)
        self._lock = threading.RLock()
        self._closed_reason: str | None = None
        self._counter = -1  # host steps since the last reset; -1: never reset
        self._procs: list[subprocess.Popen] = []
        self._conns: list[Connection] = []
        self._pollers: list[select.poll] = []  # one per worker, reused (Connection.poll builds a selector per call)
        self._local: list[_EnvGroup] = []
        # Closes at garbage collection and at interpreter exit, without keeping `self` alive.
        self._finalizer = weakref.finalize(self, _shutdown, self._procs, self._conns, self._local)
        parts = num_workers + share_with_host
        bounds = np.linspace(0, num_envs, parts + 1).round().astype(int)
        slices = [slice(int(lo), int(hi)) for lo, hi in itertools.pairwise(bounds)]
        self._worker_slices = slices[:num_workers]
        self._local_slice = slices[-1] if share_with_host else slice(0, 0)
        make_kwargs = dict(make_kwargs or {})
        try:
            for sl in self._worker_slices:  # start them all first: they build their envs in parallel
                self._start_worker(sl.stop - sl.start, make_kwargs)
            specs = []
            if share_with_host:
                k = self._local_slice.stop - self._local_slice.start
                self._local.append(_EnvGroup(env_id, k, episode_length, make_kwargs, time_scale))
                specs.append(self._local[0].spec())
            for index in range(num_workers):
                status, payload = self._recv(index, STARTUP_TIMEOUT_S, pickled=True)
                if status != "ok":
                    raise HostEnvError(f"worker {index} of host env {env_id} failed to start:\n{payload}")
                specs.append(payload)
        except BaseException:
            self.close("it failed to start")
            raise
        spec = specs[0]
        self.obs_size: int = spec["obs_size"]
        self.action_size: int = spec["action_size"]
        self.action_low: np.ndarray = spec["action_low"]
        self.action_high: np.ndarray = spec["action_high"]
        self.dt: float = spec["dt"]
        self.info_names: tuple[str, ...] = tuple(spec["info_names"])
        self.row_size = row_size(spec)
        _REGISTRY.add(self)

    def _start_worker(self, num_envs: int, make_kwargs: dict[str, Any]) -> None:
        proc, conn = _start_worker_process()
        self._procs.append(proc)
        self._conns.append(conn)
        poller = select.poll()
        poller.register(conn.fileno(), select.POLLIN)
        self._pollers.append(poller)
        try:
            conn.send((self.env_id, num_envs, self.episode_length, make_kwargs, self.time_scale, list(sys.path)))
        except (OSError, ValueError) as error:
            raise HostEnvError(self._dead_worker_message(len(self._procs) - 1)) from error

    # -- lifecycle ----------------------------------------------------------------------------------------------

    @property
    def closed(self) -> bool:
        return self._closed_reason is not None

    @property
    def worker_pids(self) -> list[int]:
        """Process ids of the live workers (empty once closed)."""
        return [proc.pid for proc in self._procs]

    def close(self, reason: str = "close() was called") -> None:
        """Shuts the workers down and closes the envs (idempotent). Later calls raise HostEnvError."""
        with self._lock:
            if self._closed_reason is None:
                self._closed_reason = reason
            self._finalizer()
        _REGISTRY.discard(self)

    def __enter__(self) -> HostVecEnv:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        where = f"closed: {self._closed_reason}" if self.closed else f"{self.num_workers} workers"
        if self.share_with_host and not self.closed:
            where += f" + {self._local_slice.stop - self._local_slice.start} envs in this process"
        return f"HostVecEnv({self.env_id!r}, num_envs={self.num_envs}, {where})"

    def _check_open(self) -> None:
        if self._closed_reason is not None:
            raise HostEnvError(
                f"host env {self.env_id} (num_envs={self.num_envs}) is closed ({self._closed_reason}); make a new one"
            )

    def _fail(self, error: BaseException) -> None:
        first_line = (str(error).splitlines() or [""])[0]
        self.close(f"a host call failed: {type(error).__name__}: {first_line}")

    # -- pipes --------------------------------------------------------------------------------------------------

    def _dead_worker_message(self, index: int) -> str:
        proc = self._procs[index]
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(0.1)
        status = "still running" if proc.returncode is None else f"exit code {proc.returncode}"
        return f"worker {index} (pid {proc.pid}) of host env {self.env_id} died ({status})"

    def _send(self, index: int, message: bytes) -> None:
        try:
            self._conns[index].send_bytes(message)
        except (OSError, ValueError) as error:
            raise HostEnvError(self._dead_worker_message(index)) from error

    def _recv(self, index: int, timeout_s: float, pickled: bool = False) -> Any:
        conn = self._conns[index]
        try:
            if not self._pollers[index].poll(1000 * timeout_s):  # readable, or EOF/error
                raise HostEnvError(f"worker {index} of host env {self.env_id} sent no reply within {timeout_s} s")
            return conn.recv() if pickled else conn.recv_bytes()
        except (EOFError, OSError) as error:
            raise HostEnvError(self._dead_worker_message(index)) from error

    def _dispatch(self, header: bytes, payload: np.ndarray, out: np.ndarray) -> None:
        """Sends rows of payload to the workers, runs this process's share meanwhile, then collects the rows of out."""
        for index, sl in enumerate(self._worker_slices):
            self._send(index, header + payload[sl].tobytes())
        if self._local:
            local = self._local[0]
            if header == _STEP:
                local.step(payload[self._local_slice], out[self._local_slice])
            else:
                local.reset(payload[self._local_slice], out[self._local_slice])
        for index, sl in enumerate(self._worker_slices):
            reply = self._recv(index, self.timeout_s)
            if reply[:4] != _OK:
                raise HostEnvError(f"worker {index} of host env {self.env_id} failed:\n{reply[4:].decode()}")
            out[sl] = np.frombuffer(reply, np.float32, offset=4).reshape(out[sl].shape)

    # -- host calls ---------------------------------------------------------------------------------------------

    def _tag(self) -> np.ndarray:
        tag = np.empty((self.num_envs, 2), np.int32)
        tag[:, 0] = self.instance_id
        tag[:, 1] = self._counter
        return tag

    def _check_tag(self, physics: np.ndarray) -> None:
        instance, counter = int(physics[0, 0]), int(physics[0, 1])
        if instance != self.instance_id:
            raise HostEnvError(
                f"EnvState.physics belongs to host env instance {instance}, not to this one "
                f"({self.instance_id}, {self.env_id})"
            )
        if self._counter < 0:
            raise HostEnvError(f"host env {self.env_id} was never reset; call reset(key) first")
        if counter != self._counter:
            raise HostEnvError(
                f"stale EnvState: it is at host step {counter} but host env {self.env_id} is at step {self._counter}; "
                "a host env cannot branch or rewind, so step only the latest state (or reset)"
            )

    def _step(self, actions: np.ndarray) -> np.ndarray:
        actions = np.ascontiguousarray(actions, np.float32)
        if actions.shape != (self.num_envs, self.action_size):
            raise HostEnvError(f"actions.shape={actions.shape} must be {(self.num_envs, self.action_size)}")
        packed = np.empty((self.num_envs, self.row_size), np.float32)
        try:
            self._dispatch(_STEP, actions, packed)
        except BaseException as error:  # KeyboardInterrupt too: the pipes may hold unread replies now
            self._fail(error)
            raise
        self._counter = (self._counter + 1) & 0x7FFFFFFF
        return packed

    def host_reset(self, seed: Any) -> tuple[np.ndarray, np.ndarray]:
        """seed: uint32 scalar -> (physics int32 [n, 2], obs float32 [n, obs_size]); sub-env i gets seed + i."""
        with self._lock:
            self._check_open()
            seeds = np.arange(self.num_envs, dtype=np.int64) + int(np.asarray(seed))
            obs = np.empty((self.num_envs, self.obs_size), np.float32)
            try:
                self._dispatch(_RESET, seeds, obs)
            except BaseException as error:
                self._fail(error)
                raise
            self._counter = 0
            return self._tag(), obs

    def host_step(self, payload: Any) -> tuple[np.ndarray, np.ndarray]:
        """payload int32 [n, 2 + act] = physics tag | bits of the float32 actions -> (physics, packed rows).

        One input array, because io_callback pays ~50 us per input (a device_put each). Packed rows: float32
        [n, row_size] = obs (after auto-reset) | final_obs | reward, terminated, truncated | info (`info_names`).
        """
        payload = np.asarray(payload)
        with self._lock:
            self._check_open()
            self._check_tag(payload[:, :2])
            packed = self._step(payload[:, 2:].view(np.float32))
            return self._tag(), packed

    def raw_step(self, physics: Any, action: Any) -> np.ndarray:
        """The plain host step, for benchmarks: NOT jittable, numpy in/out, no clipping, results discarded.

        Steps every sub-env once with `action` (float32 [n, act], as given) through the same pipes as `step`
        (ended sub-envs are still reset: a host episode cannot be left ended). Returns the new physics tag; pass
        it back in, or use `state._replace(physics=jnp.asarray(tag))` to go on with `step`.
        """
        with self._lock:
            self._check_open()
            self._check_tag(np.asarray(physics))
            self._step(np.asarray(action))
            return self._tag()


def close_all() -> None:
    """Closes every host env of this process (also run at interpreter exit)."""
    for host in list(_REGISTRY):
        host.close("close_all() was called")


atexit.register(close_all)


# ---------------------------------------------------------------------------------------------------------------
# Builders.


def positive_int(field: str, value: object) -> int:
    """``value`` as an int, or ValueError naming ``env.<field>`` unless it is an integer >= 1."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ValueError(f"env.{field}={value!r} must be an integer >= 1")
    return int(value)


def _available_cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def default_workers(num_envs: int) -> tuple[int, bool]:
    """(num_workers, share_with_host) used when make_gym_vec_env gets num_workers=None.

    One env, or one core: everything in this process (no IPC). Otherwise min(num_envs, cores) processes step
    the envs: this one (it would only wait for the workers otherwise) and min(num_envs, cores) - 1 workers.
    benchmarks/host_loop.py env compares the layouts.
    """
    cores = _available_cores()
    if num_envs == 1 or cores == 1:
        return 0, True
    return min(num_envs, cores) - 1, True


