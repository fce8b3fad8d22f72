"""Where the package's own files are. The Hydra config tree (``configs/``: envs, algorithms, experiments, campaigns,
sweeps) ships inside the package and is found through package resources, so an installed wheel trains, runs
campaigns and reports from any folder, not only from a checkout."""

from importlib import resources
from pathlib import Path


def config_dir() -> Path:
    """The package's Hydra config tree (``susacer_jax/configs``)."""
    return Path(str(resources.files("susacer_jax") / "configs"))


def config_group(group: str) -> Path:
    """One group of the config tree (``algo``, ``campaign``, ``experiment``, ...)."""
    return config_dir() / group
