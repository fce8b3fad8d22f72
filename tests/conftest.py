"""Shared test helpers: a tiny training config composed through Hydra, and JAX's persistent compile cache."""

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


@pytest.fixture(scope="session", autouse=True)
def compilation_cache():
    # Compiled Brax steps are reused across the tests' runs (and across test sessions on the same machine).
    envs.enable_compilation_cache()
