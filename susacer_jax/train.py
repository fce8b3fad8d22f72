"""Train any registered algorithm: ``python -m susacer_jax.train env=hopper algo=susacer num_envs=64 seed=0``.

The command line (Hydra: the package's ``configs/`` is the config tree, ``-m`` sweeps, ``resume=RUN_DIR`` continues a
run). The loop itself is ``susacer_jax.run.loop.train``, which also serves sweeps and campaigns.

Before Hydra makes a run folder, ``preflight`` composes the command line's config (a sweep's first point) and checks
it: a bad override, a key that no config file defines (``+algo.actor_lrr=1e-3``) or a bad value stops with one
``error: ...`` line and exit code 2, leaving nothing on disk; a resume whose budget the run has already reached says
so and exits 0 without touching the run folder.
"""

import difflib
import logging
import sys

import hydra
import jax.numpy as jnp
from omegaconf import DictConfig, OmegaConf

import envs
from susacer_jax.config import ConfigError
from susacer_jax.paths import config_dir
from susacer_jax.run import checkpoint
from susacer_jax.run.loop import TrainingDiverged, nothing_to_train, train
from susacer_jax.run.plan import plan_run

CONFIG_DIR = config_dir()
# Hydra's own flags: a command line with any other flag (--cfg, --help, --info, ...) is Hydra's to handle.
MULTIRUN_FLAGS = ("-m", "--multirun")
EXIT_BAD_INPUT = 2  # every bad-input error of the project's command lines (argparse's code too)


def preflight(argv: list[str]) -> int | None:
    """Check the run that ``argv`` (the command line's arguments) describes, before Hydra acts on it; the exit code
    to stop with, or None to go on. A sweep (``-m``) is checked at its first point."""
    from hydra import compose, initialize_config_dir
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    args = [a for a in argv if a not in MULTIRUN_FLAGS]
    if any(a.startswith("-") for a in args):
        return None
    try:
        parsed = OverridesParser.create().parse_overrides(args)
        first = [f"{o.input_line.split('=', 1)[0]}={next(iter(o.sweep_string_iterator()))}"
                 if o.is_sweep_override() else o.input_line for o in parsed]
        added = [(o, line) for o, line in zip(parsed, first, strict=True)
                 if (o.is_add() or o.is_force_add()) and not _is_group(o.key_or_group)]
        adding = {line for _, line in added}
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
            try:
                cfg = compose("config", overrides=first)
            except (HydraException, OmegaConfBaseException) as error:
                raise ConfigError(_composition_error(error, first, compose)) from None
            if added:
                _check_added(added, compose("config", overrides=[line for line in first if line not in adding]))
    except (HydraException, OmegaConfBaseException) as error:
        print(f"error: {str(error).strip().splitlines()[0]}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        if cfg.get("resume"):
            task = [line for line in first if not line.lstrip("~+").startswith("hydra")]  # as Hydra's task list
            cfg = checkpoint.resume_config(cfg.resume, task, cfg)
        plan = plan_run(cfg)
        checkpoint.settings(cfg)
        if cfg.get("resume"):
            trained = checkpoint.trained_steps(cfg.resume)
            if plan.env_steps <= trained:
                print(nothing_to_train(cfg.resume, trained, plan.env_steps))
                return 0
    except (ConfigError, checkpoint.CheckpointError) as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return None


def _is_group(name: str) -> bool:
    """A config group (``+sweep=ablation``), not a key: a folder of the config tree or one of Hydra's own groups."""
    return name.startswith("hydra") or (CONFIG_DIR / name.split("@")[0]).is_dir()


def _composition_error(error: Exception, overrides: list[str], compose) -> str:
    """Hydra's first line, with the group's options where it names a missing config, and the nearest key where it
    names one that no config file defines."""
    lines = str(error).strip().splitlines()
    line = lines[0]
    for i, text in enumerate(lines):
        if text.startswith("Available options in "):  # then one option a line, tab-indented
            options = [o.strip() for o in lines[i + 1:] if o.startswith("\t") and "=" not in o]
            line += f". {text} {', '.join(options)}"
            break
    if line.startswith("Could not override '"):
        key = line.split("'")[1]
        rest = [o for o in overrides if o.split("=", 1)[0] != key]
        try:
            near = nearest_key(key, _dotted_keys(compose("config", overrides=rest)))
        except Exception:  # the rest does not compose either: Hydra's line is all there is to say
            near = None
        if near:
            line += f" No config file defines {key}; did you mean {near}?"
    return line


def _check_added(added: list, reference: DictConfig) -> None:
    """Reject ``+key=value`` / ``++key=value`` overrides whose key no config file defines: nothing reads them."""
    keys = _dotted_keys(reference)
    for override, line in added:
        key = override.key_or_group
        if OmegaConf.select(reference, key, default=_MISSING) is not _MISSING:
            continue
        near = nearest_key(key, keys)
        hint = f"; did you mean {near}? (set it without '+')" if near else ""
        raise ConfigError(f"{line}: {key} is not a setting of any algorithm, env or run, so nothing would read "
                          f"it{hint}")


_MISSING = object()


def nearest_key(key: str, keys: list[str]) -> str | None:
    """The defined key nearest to a misspelt one: a sibling with a similar name, else a similar dotted path."""
    parent, _, leaf = key.rpartition(".")
    siblings = {k.rpartition(".")[2]: k for k in keys if k.rpartition(".")[0] == parent}
    near = difflib.get_close_matches(leaf, list(siblings), n=1, cutoff=0.6)
    if near:
        return siblings[near[0]]
    near = difflib.get_close_matches(key, keys, n=1, cutoff=0.8)
    return near[0] if near else None


def _dotted_keys(node: DictConfig, prefix: str = "") -> list[str]:
    keys = []
    for key, value in node.items():
        path = f"{prefix}{key}"
        keys.append(path)
        if isinstance(value, DictConfig):
            keys.extend(_dotted_keys(value, f"{path}."))
    return keys


def _run_dir_resolver(resume: str | None, default: str) -> str:
    # hydra.run.dir: a resumed run writes into its own folder
    return str(resume) if resume else default


def register_resolvers() -> None:
    """The resolver susacer_jax/configs/config.yaml's hydra.run.dir uses (Hydra resolves it before the task starts)."""
    if not OmegaConf.has_resolver("susacer_run_dir"):
        OmegaConf.register_new_resolver("susacer_run_dir", _run_dir_resolver)


@hydra.main(config_path="configs", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig

    logging.getLogger("jax").setLevel(logging.WARNING)  # Hydra sets the root logger to INFO
    envs.enable_compilation_cache()
    try:
        run_dir = HydraConfig.get().runtime.output_dir
        if cfg.get("resume"):
            cfg = checkpoint.resume_config(cfg.resume, HydraConfig.get().overrides.task, cfg)
            run_dir = cfg.resume
        train(cfg, run_dir)
    except (ConfigError, ValueError, TrainingDiverged, checkpoint.CheckpointError, OSError) as error:
        if isinstance(error, ValueError) and not isinstance(error, ConfigError) and "env." not in str(error):
            raise
        message = f"cannot write the run folder: {error}" if isinstance(error, OSError) else str(error)
        print(f"error: {message}", file=sys.stderr)
        sys.exit(EXIT_BAD_INPUT)


if __name__ == "__main__":
    envs.sharding.use_every_core()  # one CPU device per core, so a run's physics can be split over them
    jnp.zeros(())  # initialise the backend before Hydra changes anything about the process
    register_resolvers()
    code = preflight(sys.argv[1:])
    if code is not None:
        sys.exit(code)
    main()
