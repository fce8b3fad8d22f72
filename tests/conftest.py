"""Shared test helpers: a tiny training config composed through Hydra, JAX's persistent compile cache, and XLA's
optimisation level for the default (fast) run."""

import contextlib
import functools
import os
from collections import Counter

import pytest
from hydra import compose, initialize_config_dir

import envs
from susacer_jax.paths import config_dir

CONFIG_DIR = str(config_dir())

# A run that takes seconds: a small Brax env, small networks, a short budget.
TINY = [
    "env=inverted_pendulum",
    "env.backend=generalized",
    "num_envs=4",
    "total_timesteps=1200",
    "eval.interval=400",
    "eval.episodes=2",
    "env.episode_length=100",
    "algo.learning_starts=200",
    "algo.updates_per_step=0.25",
    "algo.batch_size=16",
    "algo.buffer_size=4000",
    "algo.hidden_sizes=[16,16]",
    "logger.progress=false",
]


QUIET = lambda *_: None  # noqa: E731  (a log that prints nothing)

# Every backend, for the tests that take a run through each (tests/test_backend_matrix.py, test_backend_failures.py).
BACKENDS = ("spring", "positional", "generalized", "mjx", "pybullet", "mujoco")
RENDERS = ("spring", "positional", "generalized")  # Brax systems the HTML viewer draws

_NOT_ALGO = [o for o in TINY if not o.startswith("algo.")]
ALGOS = {
    "susacer": [*TINY, "algo=susacer", "algo.e0=3", "algo.te=1000"],  # 1200 steps, evaluations every 400
    "sac": [*TINY, "algo=sac"],
    "ppo": [*_NOT_ALGO, "algo=ppo", "algo.horizon=8", "algo.minibatch_size=8", "algo.epochs=2",
            "algo.hidden_sizes=[16,16]", "total_timesteps=256", "eval.interval=64"],
}


def cell_overrides(backend: str, algo: str) -> list[str]:
    """A tiny run of ``algo`` on ``backend`` (tests/test_backend_matrix.py, test_backend_failures.py)."""
    # Host simulators: the same task (inverted pendulum) with one env per process, and one episode per evaluation.
    host = ["num_envs=2", "eval.episodes=1"] if backend in ("pybullet", "mujoco") else []
    return [*ALGOS[algo], f"env.backend={backend}", *host]


def compose_config(*overrides: str):
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose("config", overrides=list(overrides))


# Compiled with LLVM's optimisation off, a tiny run's programs compile faster and run slower. The default run's
# budgets are tiny, so compiling dominates it and the default run takes less time from an empty cache (measured:
# docs/benchmarks.md, "Test suite"). The slow tests train for real and keep XLA's default. Only the XLA backend's
# code generation changes, never what a program computes; the flag is part of the compilation cache's key, so these
# programs never mix with the default ones.
FAST_RUN_XLA_FLAG = "--xla_backend_optimization_level=0"


def pytest_configure(config):
    # Before any test runs, so before JAX starts its backend (XLA reads XLA_FLAGS then); CLI subprocesses inherit it.
    # The run has one pytest-xdist worker per core (pyproject's addopts): on a GPU machine each worker would otherwise
    # claim 75% of the GPU's memory at start-up and the second one would fail; allocating on demand lets them share it.
    os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
    flags = os.environ.get("XLA_FLAGS", "")
    if "not slow" in (config.option.markexpr or "") and "xla_backend_optimization_level" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {FAST_RUN_XLA_FLAG}".strip()


@pytest.fixture(scope="session", autouse=True)
def compilation_cache():
    # Compiled Brax steps are reused across the tests' runs (and across test sessions on the same machine).
    envs.enable_compilation_cache()


@contextlib.contextmanager
def counting_traces(*evaluator_modules):
    """Counts how often a run's two programs are traced, so compiled: every algorithm's ``train_chunk`` and the
    evaluator that ``make_evaluator`` builds in each of ``evaluator_modules``. A test-side wrapper around the real
    functions (tracing calls the Python function once per compilation); yields the Counter."""
    from susacer_jax.algos import acer, ppo, sac

    counts = Counter()

    def counted(function, name):
        @functools.wraps(function)
        def wrapper(*args, **kwargs):
            counts[name] += 1
            return function(*args, **kwargs)

        return wrapper

    with pytest.MonkeyPatch.context() as patch:
        for agent_type in (acer.Acer, sac.Sac, ppo.Ppo):
            patch.setattr(agent_type, "train_chunk", counted(agent_type.train_chunk, "train_chunk"))
        for module in evaluator_modules:
            build = module.make_evaluator
            patch.setattr(module, "make_evaluator", lambda *a, _build=build, **k: counted(_build(*a, **k), "evaluate"))
        yield counts


@contextlib.contextmanager
def small_tmpfs(mount_point, size: str):
    """A real, small disk: a tmpfs of ``size`` (``96k``) mounted at ``mount_point`` while the block runs (needs root
    to mount; the test is skipped where it cannot)."""
    import subprocess

    mount_point.mkdir(parents=True, exist_ok=True)
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mount_point)],
                             capture_output=True)
    if mounted.returncode != 0:
        pytest.skip("cannot mount a small tmpfs here (needs root): " + mounted.stderr.decode().strip())
    try:
        yield mount_point
    finally:
        subprocess.run(["umount", str(mount_point)], check=True)
