"""Per-env tuned settings (susacer_jax/configs/tuned/<env>_<algo>.yaml): what takes them and what does not."""

from pathlib import Path

import pytest
import yaml
from conftest import CONFIG_DIR, compose_config
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

CONFIGS = Path(CONFIG_DIR)
TUNED = sorted(p.stem for p in (CONFIGS / "tuned").glob("*.yaml"))
EXPERIMENTS = sorted(p.stem for p in (CONFIGS / "experiment").glob("*.yaml"))
TUNING_SWEEPS = sorted(p.stem for p in (CONFIGS / "sweep").glob("tune_*.yaml"))


def _choice(*overrides: str) -> str | None:
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("config", overrides=list(overrides), return_hydra_config=True)
    return cfg.hydra.runtime.choices.get("tuned@algo")


def test_hopper_and_ant_take_their_tuned_settings():
    # docs/tuning.md: hopper steps 1, 5 and 9 (gamma 0.997, normalised inputs, linear step sizes), ant steps 6 and 9
    # (normalised inputs, gamma 0.99, linear). ACER takes SusACER's settings for the env, so the two differ only in
    # the sustain.
    for env, tuned in (("hopper", (0.997, True, "linear")), ("ant", (0.99, True, "linear"))):
        for algo in ("susacer", "acer"):
            a = compose_config(f"env={env}", f"algo={algo}").algo
            assert (a.gamma, a.normalize_obs, a.lr_schedule) == tuned
    assert compose_config("env=hopper", "algo=acer").algo.e0 == 1
    # PPO on ant: the entropy bonus of docs/tuning.md's "PPO" section; PPO on hopper keeps configs/algo/ppo.yaml.
    assert compose_config("env=ant", "algo=ppo").algo.entropy_coef == 0.01
    assert compose_config("env=hopper", "algo=ppo").algo.entropy_coef == 0.0
    # Envs without a tuned file keep susacer_jax/configs/algo/.
    a = compose_config("env=halfcheetah").algo
    assert (a.gamma, a.normalize_obs, a.lr_schedule) == (0.99, False, "constant")
    # The command line still wins, and ~tuned@algo drops the tuned file.
    assert compose_config("env=hopper", "algo.gamma=0.95").algo.gamma == 0.95
    assert compose_config("env=hopper", "~tuned@algo").algo.gamma == 0.99


@pytest.mark.parametrize("name", TUNED)
def test_tuned_files_set_only_keys_of_their_algorithm(name):
    # A misspelt key would otherwise be merged into algo silently and change nothing.
    env, algo = name.split("_", 1)
    assert (CONFIGS / "env" / f"{env}.yaml").exists() and (CONFIGS / "algo" / f"{algo}.yaml").exists()
    tuned = yaml.safe_load((CONFIGS / "tuned" / f"{name}.yaml").read_text())
    keys = set(tuned) - {"defaults"}
    embedded = set(OmegaConf.to_container(compose_config(f"algo={algo}", "~tuned@algo").algo))
    assert keys <= embedded, keys - embedded


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_experiments_never_take_tuned_settings(experiment):
    # A fixed protocol (the paper's, the time-scale campaign's) must not change when a tuned default does.
    for name in TUNED:
        algo = name.split("_", 1)[1]
        assert _choice(f"experiment={experiment}", f"algo={algo}") is None


@pytest.mark.parametrize("sweep", TUNING_SWEEPS)
def test_tuning_sweeps_start_from_the_embedded_defaults(sweep):
    # Their commands in docs/tuning.md reproduce the stored runs under results/tuning/.
    for name in TUNED:
        env, algo = name.split("_", 1)
        assert _choice(f"+sweep={sweep}", f"env={env}", f"algo={algo}") is None
    assert _choice("env=hopper") == "hopper_susacer"
