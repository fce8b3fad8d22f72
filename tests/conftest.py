"""Shared test helpers: a tiny training config composed through Hydra, JAX's persistent compile cache, and XLA's
optimisation level for the default (fast) run."""

import os
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

import envs

CONFIG_DIR = str(Path(__file__).resolve().parents[1] / "configs")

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


def compose_config(*overrides: str):
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose("config", overrides=list(overrides))


# Compiled with LLVM's optimisation off, a tiny run's programs compile ~20% faster and run ~4-5x slower. The default
# run's budgets are tiny, so compiling dominates it: on a 2-core AVX-512 Xeon, from an empty cache, three runs with
# this flag took 12:36-15:04 wall and 16:08-17:19 CPU, one without it 15:09 wall and 19:50 CPU (warm cache: 7:03
# with, 6:45 without). The slow tests train for real and keep XLA's default. Only the XLA backend's code generation
# changes, never what a program computes; the flag is part of the compilation cache's key, so these programs never
# mix with the default ones.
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
