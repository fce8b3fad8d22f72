"""Checkpoints of a run: the whole train state (orbax) plus the host loop's state, validated before use.

Layout: ``CHECKPOINTS/step_<env steps, 10 digits>/`` holds orbax's files and, written last, ``susacer.json``: a
manifest with the size and SHA-256 of every orbax file, the host loop's state (the chunk reached, the evaluation and
metric rows so far, time totals) and the run's config.yaml. ``CHECKPOINTS`` is ``RUN_DIR/checkpoints/``, or the
folder ``checkpoint.dir`` names (as the run's config.yaml records it): a place outside a work tree that may be laid
anew, where the run folder can be rebuilt from its newest checkpoint alone (``restore_run_folder``).

Orbax writes a checkpoint into a temporary folder (``*.orbax-checkpoint-tmp*``) and renames it into place, and the
manifest is itself written atomically after that rename, so a folder without a manifest that matches its files is
a checkpoint that was cut short or damaged: ``latest_valid`` skips it with a message and takes the previous good
one.

The train state is an opaque pytree; the only field used by name is ``actor_params`` (``restore_actor``, for
evaluation), and ``replay`` when ``checkpoint.replay=false`` leaves the replay buffer out.
"""

import contextlib
import dataclasses
import hashlib
import json
import logging
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np
import orbax.checkpoint as ocp

from susacer_jax.config import ConfigError
from susacer_jax.files import write_atomic

FORMAT = 1
MANIFEST = "susacer.json"
FOLDER = "checkpoints"
PREFIX = "step_"
ORBAX_TMP = ".orbax-checkpoint-tmp"
SPACE_MARGIN = 1 << 20  # bytes of metadata beyond the arrays' own, a generous bound


class CheckpointError(RuntimeError):
    """A checkpoint could not be written or used; the message is one line saying which and why."""


@dataclasses.dataclass(frozen=True)
class CheckpointSettings:
    every: int  # evaluations between checkpoints (the end of a run writes one too); 0: no checkpoints
    keep: int  # the newest ``keep`` checkpoints are kept
    replay: bool  # include the replay buffer (needed to resume)
    stop_after: float | None = None  # seconds: stop at the first checkpoint after this much wall time; None: never
    dir: str | None = None  # where the checkpoints live (``~`` allowed); None: RUN_DIR/checkpoints

    @property
    def enabled(self) -> bool:
        return self.every > 0


class Checkpoint(NamedTuple):
    """One validated checkpoint: its folder, env step, and the host loop state saved with it."""

    path: Path
    step: int
    loop: dict  # chunk, evaluations, metrics, train_s, eval_s, wall_s, code (the provenance of the run so far)
    replay: bool


def settings(cfg: Any) -> CheckpointSettings:
    """The checkpoint.* config, checked (one-line ConfigError naming the field)."""
    node = cfg.get("checkpoint") or {}
    values = {"every": node.get("every", 1), "keep": node.get("keep", 3), "replay": node.get("replay", True)}
    for field, low in (("every", 0), ("keep", 1)):
        value = values[field]
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ConfigError(f"checkpoint.{field}={value!r} must be an integer >= {low}")
    if not isinstance(values["replay"], bool):
        raise ConfigError(f"checkpoint.replay={values['replay']!r} must be true or false")
    stop_after = node.get("stop_after")
    if stop_after is not None:
        stop_after = duration_seconds(stop_after, "checkpoint.stop_after")
        if values["every"] == 0:
            raise ConfigError("checkpoint.stop_after needs checkpoints (checkpoint.every >= 1): a run stops at one")
    folder = node.get("dir")
    if folder is not None and (not isinstance(folder, str) or not folder.strip()):
        raise ConfigError(f"checkpoint.dir={folder!r} must be a folder path (or null: RUN_DIR/checkpoints)")
    return CheckpointSettings(**values, stop_after=stop_after, dir=folder)


DURATION_UNITS = {"s": 1, "m": 60, "h": 3600, "d": 86400}


def duration_seconds(value: Any, field: str) -> float:
    """A duration given as seconds (a number) or as a number with one unit, ``90m``, ``2.5h``, ``1d``; seconds.

    ConfigError naming ``field`` for anything else, zero or negative."""
    text = str(value).strip()
    number, unit = (text[:-1], text[-1]) if text and text[-1] in DURATION_UNITS else (text, "s")
    try:
        seconds = float(number) * DURATION_UNITS[unit]
    except ValueError:
        seconds = None
    if isinstance(value, bool) or seconds is None or not seconds > 0 or seconds == float("inf"):
        raise ConfigError(f"{field}={value!r} must be a positive duration: seconds, or a number with s, m, h or d "
                          "(90m, 2.5h)")
    return seconds


def checkpoint_root(run_dir: str | Path) -> Path:
    """The folder of a run's checkpoints: ``checkpoint.dir`` of its config.yaml where set, else RUN_DIR/checkpoints.

    Read from the run's own config.yaml, so that training, resume, evaluate, render and campaigns all agree."""
    folder = recorded_dir(run_dir)
    return folder if folder is not None else Path(run_dir) / FOLDER


def record_dir(run_dir: str | Path, folder: Path) -> None:
    """Set ``checkpoint.dir`` in a run's config.yaml (its checkpoints were moved to ``folder``): what a resume,
    evaluate and render then read. Only checkpoint.* may change over a run's life, so the run stays the same run."""
    from omegaconf import OmegaConf

    path = Path(run_dir) / "config.yaml"
    config = OmegaConf.load(path)
    OmegaConf.set_struct(config, False)
    config.checkpoint = OmegaConf.merge(config.get("checkpoint") or {}, {"dir": str(folder)})
    write_atomic(path, OmegaConf.to_yaml(config))


def recorded_dir(run_dir: str | Path) -> Path | None:
    """``checkpoint.dir`` as the run's config.yaml records it (``~`` expanded), or None (unset, or no config.yaml)."""
    import yaml

    try:
        config = yaml.safe_load((Path(run_dir) / "config.yaml").read_text()) or {}
    except (OSError, yaml.YAMLError):
        return None
    folder = (config.get("checkpoint") or {}).get("dir") if isinstance(config, dict) else None
    return Path(folder).expanduser() if isinstance(folder, str) and folder.strip() else None


def step_path(run_dir: str | Path, step: int) -> Path:
    return checkpoint_root(run_dir) / f"{PREFIX}{step:010d}"


def _files(path: Path) -> dict[str, list]:
    """{relative path: [size, sha256]} of every file in a checkpoint folder but the manifest."""
    files = {}
    for file in sorted(p for p in path.rglob("*") if p.is_file() and p.name != MANIFEST):
        digest = hashlib.sha256()
        with open(file, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                digest.update(block)
        files[str(file.relative_to(path))] = [file.stat().st_size, digest.hexdigest()]
    return files


def _saved_tree(state: Any, replay: bool) -> Any:
    if not replay and hasattr(state, "replay"):
        state = state._replace(replay=None)
    return _without_empty(state)


def _is_empty(x: Any) -> bool:
    return getattr(x, "size", None) == 0


def _without_empty(tree: Any) -> Any:
    """``tree`` with every zero-size array replaced by None. Orbax cannot save a zero-size array, and MuJoCo's
    state (MJX) holds some (``act`` of a model without actuator activations); a zero-size array holds no values,
    so restoring takes it, shape and dtype, from the tree restored into (``_with_empty``)."""
    return jax.tree.map(lambda x: None if _is_empty(x) else x, tree)


def _with_empty(restored: Any, like: Any) -> Any:
    """``restored`` (saved through ``_without_empty``) with ``like``'s zero-size arrays put back in place."""
    like_leaves, treedef = jax.tree.flatten(like)
    restored_leaves = jax.tree.leaves(restored, is_leaf=lambda x: x is None)
    if len(restored_leaves) != len(like_leaves):  # a checkpoint of another shape: orbax has already refused it
        return restored
    leaves = [fresh if _is_empty(fresh) else saved for fresh, saved in zip(like_leaves, restored_leaves, strict=True)]
    return jax.tree.unflatten(treedef, leaves)


def written_bytes(tree: Any) -> int:
    """About how many bytes a checkpoint of ``tree`` (a saved train state) takes on disk: every array whole, except
    a replay buffer, of which only the filled rows count. The rows not yet written are zeros, which the checkpoint's
    compressed chunks store in next to nothing, and a 1e6-row buffer is mostly such rows early in a run."""
    total = sum(x.nbytes for x in jax.tree.leaves(tree))
    replay = getattr(tree, "replay", None)
    if replay is None or not hasattr(replay, "size") or not hasattr(replay, "data"):
        return total
    rows = jax.tree.leaves(replay.data)
    capacity = rows[0].shape[0] if rows and rows[0].ndim else 0
    if capacity:
        filled = min(int(np.max(jax.device_get(replay.size))), capacity)
        total -= sum(x.nbytes for x in rows) * (capacity - filled) // capacity
    return total


def save(run_dir: str | Path, step: int, state: Any, loop: dict, config: CheckpointSettings) -> Path:
    """Write the checkpoint of ``state`` at env step ``step`` with the host ``loop`` state; keep the newest K."""
    path = step_path(run_dir, step)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        remove_unfinished(run_dir)
        if path.exists():  # a damaged checkpoint at this step, or one from before a resume: replace it
            shutil.rmtree(path)
        tree = _saved_tree(state, config.replay)
        # Check the space first: a write that fails inside orbax's threads leaves noise on stderr.
        need = written_bytes(tree) + SPACE_MARGIN
        free = shutil.disk_usage(path.parent).free
        if free < need:
            raise CheckpointError(f"could not write checkpoint {path}: not enough free disk space (it needs about "
                                  f"{need / 2**20:.1f} MiB, {free / 2**20:.1f} MiB are free)")
        with _orbax_quiet():
            ocp.PyTreeCheckpointer().save(path.absolute(), tree)
        manifest = {"format": FORMAT, "step": int(step), "replay": config.replay, "files": _files(path),
                    "loop": loop, "run_config": _read_text(Path(run_dir) / "config.yaml")}
        write_atomic(path / MANIFEST, json.dumps(manifest) + "\n")
    except Exception as error:  # orbax and tensorstore wrap OSErrors in their own types: report one line
        remove_unfinished(run_dir)
        shutil.rmtree(path, ignore_errors=True)
        if isinstance(error, CheckpointError):
            raise
        if "no space left" in str(error).lower():  # the estimate fitted, the disk did not
            raise CheckpointError(f"could not write checkpoint {path}: not enough free disk space "
                                  f"({shutil.disk_usage(path.parent).free / 2**20:.1f} MiB are free)") from error
        raise CheckpointError(f"could not write checkpoint {path}: {_first_line(error)}") from error
    prune(run_dir, config.keep)
    return path


def _read_text(path: Path) -> str | None:
    try:
        return path.read_text()
    except OSError:
        return None


def restore_run_folder(run_dir: str | Path, checkpoints: str | Path, log: Callable[[str], Any] = print) -> bool:
    """Rebuild a run folder that is gone (a work tree laid anew between sittings) from the newest valid checkpoint
    in ``checkpoints``: its config.yaml, as the manifest holds it. A resume then writes the CSV files back from the
    checkpoint's rows. False (nothing written) when the folder has its config.yaml or no checkpoint can give one."""
    run_dir = Path(run_dir)
    if (run_dir / "config.yaml").is_file():
        return False
    found = latest_valid(run_dir, log, root=Path(checkpoints))
    text = None if found is None else json.loads((found.path / MANIFEST).read_text()).get("run_config")
    if not text:
        return False
    run_dir.mkdir(parents=True, exist_ok=True)
    write_atomic(run_dir / "config.yaml", text)
    log(f"{run_dir}: run folder rebuilt from {found.path} (step {found.step})")
    return True


@contextlib.contextmanager
def _orbax_quiet():
    """Orbax logs a failed write's traceback from its writer thread (absl logging); the error is reported once,
    as one line, by ``save``."""
    absl_logger = logging.getLogger("absl")
    level = absl_logger.level
    absl_logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        absl_logger.setLevel(level)


def _first_line(error: BaseException) -> str:
    text = str(error).strip() or type(error).__name__
    return text.splitlines()[0][:300]


def remove_unfinished(run_dir: str | Path) -> None:
    """Delete orbax's temporary folders (left by a process killed while saving)."""
    root = checkpoint_root(run_dir)
    if root.is_dir():
        for tmp in root.glob(f"*{ORBAX_TMP}*"):
            shutil.rmtree(tmp, ignore_errors=True)


def checkpoint_steps(run_dir: str | Path, root: Path | None = None) -> list[tuple[int, Path]]:
    """(step, folder) of every checkpoint folder of a run, newest first (valid or not); ``root``: look there
    instead of the run's own checkpoint folder."""
    root = checkpoint_root(run_dir) if root is None else root
    found = []
    for path in root.glob(f"{PREFIX}*") if root.is_dir() else ():
        suffix = path.name[len(PREFIX):]
        if path.is_dir() and suffix.isdigit():
            found.append((int(suffix), path))
    return sorted(found, reverse=True)


def trained_steps(run_dir: str | Path) -> int:
    """The env steps a run has trained: ``env_steps`` of its summary.json once it has ended, else the step of its
    newest valid checkpoint (the one a resume continues from), else 0."""
    try:
        return int(json.loads((Path(run_dir) / "summary.json").read_text())["env_steps"])
    except (OSError, ValueError, KeyError, TypeError):
        pass
    found = latest_valid(run_dir, log=lambda *_: None)
    return found.step if found is not None else 0


def prune(run_dir: str | Path, keep: int) -> None:
    for _, path in checkpoint_steps(run_dir)[keep:]:
        shutil.rmtree(path, ignore_errors=True)


def validate(path: Path) -> Checkpoint:
    """The checkpoint in ``path``, or CheckpointError saying why it cannot be used."""
    manifest_path = path / MANIFEST
    if not manifest_path.is_file():
        raise CheckpointError(f"{path}: no {MANIFEST} (the checkpoint was not finished)")
    try:
        manifest = json.loads(manifest_path.read_text())
        expected, step, loop = manifest["files"], int(manifest["step"]), manifest["loop"]
    except (ValueError, KeyError, TypeError) as error:
        raise CheckpointError(f"{path}: unreadable {MANIFEST} ({_first_line(error)})") from error
    if manifest.get("format") != FORMAT:
        raise CheckpointError(f"{path}: checkpoint format {manifest.get('format')!r}, this version reads {FORMAT}")
    actual = _files(path)
    for name, (size, digest) in expected.items():
        if name not in actual:
            raise CheckpointError(f"{path}: file {name} is missing")
        if actual[name][0] != size:
            raise CheckpointError(f"{path}: file {name} has {actual[name][0]} bytes, the manifest says {size}")
        if actual[name][1] != digest:
            raise CheckpointError(f"{path}: file {name} does not match its checksum")
    return Checkpoint(path=path, step=step, loop=loop, replay=bool(manifest.get("replay", True)))


def latest_valid(run_dir: str | Path, log: Callable[[str], Any] = print, step: int | None = None,
                 root: Path | None = None) -> Checkpoint | None:
    """The newest checkpoint that passes ``validate`` (or the one at ``step``); damaged ones are skipped with a
    message. None when the run has no usable checkpoint. ``root``: as for ``checkpoint_steps``."""
    candidates = checkpoint_steps(run_dir, root)
    if step is not None:
        candidates = [(s, p) for s, p in candidates if s == step]
        if not candidates:
            steps = ", ".join(str(s) for s, _ in checkpoint_steps(run_dir)) or "none"
            raise CheckpointError(f"checkpoint={step}: no checkpoint at that step in {run_dir} (steps: {steps})")
    for _, path in candidates:
        try:
            return validate(path)
        except CheckpointError as error:
            log(f"skipping damaged checkpoint: {error}")
            if step is not None:
                raise
    return None


def _restore(checkpoint: Checkpoint, like: Any, partial: bool = False) -> Any:
    target = _without_empty(like)
    try:
        restored = ocp.PyTreeCheckpointer().restore(
            checkpoint.path.absolute(),
            args=ocp.args.PyTreeRestore(
                item=target,
                restore_args=ocp.checkpoint_utils.construct_restore_args(target),
                partial_restore=partial,
            ),
        )
    except Exception as error:
        raise CheckpointError(f"could not restore {checkpoint.path}: {_first_line(error)}") from error
    return _with_empty(restored, like)


def restore_state(checkpoint: Checkpoint, like: Any) -> Any:
    """The saved train state, shaped (and placed) like ``like`` (a freshly initialised state of the same run)."""
    if not checkpoint.replay:
        raise CheckpointError(
            f"{checkpoint.path} was written with checkpoint.replay=false: it holds no replay buffer, so it can be "
            "evaluated or rendered but not resumed"
        )
    return _restore(checkpoint, like)


def restore_actor(checkpoint: Checkpoint, like_actor_params: Any) -> Any:
    """Only the actor parameters of a checkpoint (evaluation and rendering), shaped like ``like_actor_params``."""
    return _restore(checkpoint, {"actor_params": like_actor_params}, partial=True)["actor_params"]


# What a resumed run may change: how long it runs, and how it logs and checkpoints. Anything else would make it
# another program than the one its checkpoints come from.
RESUME_OVERRIDABLE = ("resume", "total_timesteps", "logger", "checkpoint")


def resume_config(run_dir: str | Path, overrides: list[str], composed: Any) -> Any:
    """The config of a resumed run: the run's own config.yaml with the allowed command-line ``overrides``
    (``key=value`` strings as Hydra records them) taken from ``composed`` (the config Hydra composed)."""
    from omegaconf import OmegaConf

    keys = [o.lstrip("~+").split("=", 1)[0] for o in overrides]
    for key, override in zip(keys, overrides, strict=True):
        if key.split(".")[0] not in RESUME_OVERRIDABLE:
            raise ConfigError(
                f"resume: {override} would change the run; only total_timesteps, logger.* and checkpoint.* can be "
                "given with resume=RUN_DIR"
            )
    config_path = Path(run_dir) / "config.yaml"
    if not config_path.is_file():
        raise ConfigError(f"resume={run_dir} is not a run folder (it has no config.yaml)")
    cfg = OmegaConf.load(config_path)
    OmegaConf.set_struct(cfg, False)
    for group in ("logger", "checkpoint"):  # run folders from before a knob existed get its default
        cfg[group] = OmegaConf.merge(composed[group], cfg.get(group) or {})
    for key in keys:
        OmegaConf.update(cfg, key, OmegaConf.select(composed, key), merge=False)
    cfg.resume = str(run_dir)
    return cfg
