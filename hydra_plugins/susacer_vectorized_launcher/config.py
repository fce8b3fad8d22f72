"""The ``vectorized`` launcher's config, registered in Hydra's ConfigStore (group ``hydra/launcher``)."""

from dataclasses import dataclass

from hydra.core.config_store import ConfigStore


@dataclass
class VectorizedLauncherConf:
    _target_: str = "hydra_plugins.susacer_vectorized_launcher.vectorized_launcher.VectorizedLauncher"
    # At most this many sweep points per compiled piece (memory: each point holds its own replay buffer).
    # null: the job configs' sweep.max_parallel, and if that is unset too, all points of a program at once.
    max_parallel: int | None = None


ConfigStore.instance().store(
    group="hydra/launcher", name="vectorized", node=VectorizedLauncherConf, provider="susacer_jax"
)
