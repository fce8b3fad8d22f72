"""A Hydra Launcher that runs a whole multirun of ``python -m susacer_jax.train`` as vectorised programs.

    python -m susacer_jax.train -m env=hopper algo.e0=2,4,8 algo.te=3e4,1e5,3e5 seed=0,1,2 hydra/launcher=vectorized

Where Hydra's basic launcher calls the task function once per job, this launcher composes every job's config
first (``load_sweep_config``), checks them all (one-line ``error: ...`` and exit code 2 on a bad key or value,
before any output folder exists or anything compiles), makes each job's output folder as Hydra does
(``hydra.sweep.dir/hydra.sweep.subdir``, with ``.hydra/{config,hydra,overrides}.yaml``), and then hands all jobs
to :func:`susacer_jax.sweep.run_sweep` at once: points that differ only in swept numbers (seed, E_0, T_E, learning
rates, b, sigma_0, gamma, bound penalty) share one vmapped program; others run as separate programs, in turn.
It returns one ``JobReturn`` per job (the point's summary dict, or the TrainingDiverged of a point that diverged).

It stands in for the task function (``susacer_jax.train.main``, which runs one job), so it only serves
susacer_jax's trainer. Jobs run in this process: ``hydra.job.chdir=true`` is not supported (runs write to
absolute folders anyway) and per-job log files are not written (progress goes to the console).
"""

from __future__ import annotations

import copy
import logging
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.core.utils import JobReturn, JobRuntime, JobStatus, configure_log, filter_overrides, setup_globals
from hydra.errors import HydraException
from hydra.plugins.launcher import Launcher
from hydra.types import HydraContext, TaskFunction
from omegaconf import DictConfig, OmegaConf, open_dict, read_write
from omegaconf.errors import OmegaConfBaseException

log = logging.getLogger(__name__)


def _fail(message: str) -> None:
    print(f"error: {' '.join(str(message).split())}", file=sys.stderr, flush=True)
    sys.exit(2)


def _one_line(error: BaseException) -> str:
    """Hydra's composition errors span lines ("Could not override 'algo.x'." / a hint / the cause)."""
    lines = []
    while error is not None and len(lines) < 6:
        lines += [line.strip() for line in str(error).splitlines()
                  if line.strip() and "full_key:" not in line and "object_type=" not in line]
        error = error.__cause__
    return " ".join(lines[:6])


def varying_overrides(job_overrides: Sequence[Sequence[str]]) -> list[list[str]]:
    """Per job, the overrides that are not the same for every job (all of them for a single job)."""
    jobs = [list(filter_overrides(o)) for o in job_overrides]
    if len(jobs) == 1:
        return jobs
    common = set.intersection(*(set(job) for job in jobs))
    return [[item for item in job if item not in common] for job in jobs]


class VectorizedLauncher(Launcher):
    def __init__(self, max_parallel: int | None = None) -> None:
        self.max_parallel = max_parallel
        self.config: DictConfig | None = None
        self.task_function: TaskFunction | None = None
        self.hydra_context: HydraContext | None = None

    def setup(self, *, hydra_context: HydraContext, task_function: TaskFunction, config: DictConfig) -> None:
        self.config = config
        self.hydra_context = hydra_context
        self.task_function = task_function
        # The sweeper composes every job's config before it launches (BasicSweeper.validate_batch_is_legal); a bad
        # key (algo.nosuch=1,2) then fails there with a multi-line Hydra message. Under this launcher it is one line.
        loader = hydra_context.config_loader
        compose = loader.load_sweep_config
        if getattr(compose, "one_line_errors", False):  # set up before
            return

        def load_sweep_config(master_config: DictConfig, sweep_overrides: list[str]) -> DictConfig:
            try:
                return compose(master_config, sweep_overrides)
            except (HydraException, OmegaConfBaseException) as error:
                _fail(_one_line(error))

        load_sweep_config.one_line_errors = True
        loader.load_sweep_config = load_sweep_config

    def _load_jobs(self, job_overrides: Sequence[Sequence[str]], initial_job_idx: int) -> list[DictConfig]:
        assert self.hydra_context is not None and self.config is not None
        loaded = []
        for offset, overrides in enumerate(job_overrides):
            idx = initial_job_idx + offset
            sweep_config = self.hydra_context.config_loader.load_sweep_config(self.config, list(overrides))
            with open_dict(sweep_config):
                sweep_config.hydra.job.id = idx
                sweep_config.hydra.job.num = idx
            loaded.append(sweep_config)
        return loaded

    def launch(self, job_overrides: Sequence[Sequence[str]], initial_job_idx: int) -> Sequence[JobReturn]:
        setup_globals()
        assert self.hydra_context is not None and self.config is not None and self.task_function is not None
        configure_log(self.config.hydra.hydra_logging, self.config.hydra.verbose)
        logging.getLogger("jax").setLevel(logging.WARNING)

        from susacer_jax import sweep  # deferred: plugin discovery imports this module, and jax is slow to import
        from susacer_jax.config import ConfigError

        sweep_configs = self._load_jobs(job_overrides, initial_job_idx)
        task_cfgs = []
        for sweep_config in sweep_configs:
            task_cfg = copy.deepcopy(sweep_config)
            with read_write(task_cfg), open_dict(task_cfg):
                del task_cfg["hydra"]
            task_cfgs.append(task_cfg)
        overrides = varying_overrides(job_overrides)
        sweep_dir = Path(str(self.config.hydra.sweep.dir))
        sweep_dir.mkdir(parents=True, exist_ok=True)  # Hydra's sweeper made it already (multirun.yaml)
        self._configure_job_logging(sweep_configs[0])
        try:
            max_parallel = self.max_parallel
            if max_parallel is None:
                values = {repr(OmegaConf.select(c, "sweep.max_parallel", default=None)) for c in task_cfgs}
                if len(values) > 1:
                    raise ConfigError(f"sweep.max_parallel must be the same for every job, got {', '.join(values)}")
                max_parallel = OmegaConf.select(task_cfgs[0], "sweep.max_parallel", default=None)
            sweep.check_max_parallel(max_parallel)
            resume = OmegaConf.select(task_cfgs[0], "sweep.resume", default=False)
            if not isinstance(resume, bool):
                raise ConfigError(f"sweep.resume={resume!r} must be true or false")
            sweep.plan_sweep(task_cfgs, overrides)  # every check, before any folder or compilation
        except ConfigError as error:
            _fail(str(error))

        log.info(f"Launching {len(job_overrides)} jobs as vectorised programs, output under {sweep_dir}")
        returns, run_dirs = [], []
        original = HydraConfig.instance().cfg
        try:
            for sweep_config, task_cfg in zip(sweep_configs, task_cfgs, strict=True):
                ret, run_dir = self._prepare_job(sweep_config, task_cfg)
                returns.append(ret)
                run_dirs.append(run_dir)
                log.info(f"\t#{sweep_config.hydra.job.num} : {' '.join(filter_overrides(ret.overrides))}")
        finally:
            HydraConfig.instance().cfg = original

        import envs

        envs.enable_compilation_cache()
        summaries = sweep.run_sweep(task_cfgs, run_dirs, max_parallel, overrides=overrides, summary_dir=sweep_dir,
                                    resume=resume)
        from susacer_jax.run.loop import TrainingDiverged

        callbacks = self.hydra_context.callbacks
        for ret, summary, sweep_config in zip(returns, summaries, sweep_configs, strict=True):
            if summary.get("status") == "completed":
                ret.status, ret.return_value = JobStatus.COMPLETED, summary
            else:
                ret.status, ret.return_value = JobStatus.FAILED, TrainingDiverged(summary.get("error"))
            callbacks.on_job_end(config=sweep_config, job_return=ret)
        return returns

    def _configure_job_logging(self, first: DictConfig) -> None:
        """hydra.job_logging once for the whole sweep (one process), its log file in the sweep folder."""
        log_config = copy.deepcopy(first)
        with read_write(log_config.hydra.runtime), open_dict(log_config.hydra.runtime):
            log_config.hydra.runtime.output_dir = os.path.abspath(str(self.config.hydra.sweep.dir))
        original = HydraConfig.instance().cfg
        HydraConfig.instance().set_config(log_config)
        try:
            configure_log(log_config.hydra.job_logging, log_config.hydra.verbose)
        finally:
            HydraConfig.instance().cfg = original

    def _prepare_job(self, sweep_config: DictConfig, task_cfg: DictConfig) -> tuple[JobReturn, Path]:
        """What Hydra's run_job does before it calls the task function: output folder, .hydra/ files, callbacks."""
        HydraConfig.instance().set_config(sweep_config)
        output_dir = Path(str(OmegaConf.select(sweep_config, "hydra.sweep.dir"))) / str(
            OmegaConf.select(sweep_config, "hydra.sweep.subdir")
        )
        with read_write(sweep_config.hydra.runtime), open_dict(sweep_config.hydra.runtime):
            sweep_config.hydra.runtime.output_dir = os.path.abspath(output_dir)
        HydraConfig.instance().set_config(sweep_config)
        output_dir.mkdir(parents=True, exist_ok=True)
        hydra_cfg = copy.deepcopy(HydraConfig.instance().cfg)
        ret = JobReturn(
            overrides=list(OmegaConf.to_container(sweep_config.hydra.overrides.task)),
            cfg=task_cfg,
            hydra_cfg=hydra_cfg,
            working_dir=os.getcwd(),
            task_name=JobRuntime.instance().get("name"),
        )
        if sweep_config.hydra.output_subdir is not None:
            hydra_output = output_dir / str(sweep_config.hydra.output_subdir)
            hydra_output.mkdir(parents=True, exist_ok=True)
            for name, node in (("config.yaml", task_cfg), ("hydra.yaml", hydra_cfg),
                               ("overrides.yaml", sweep_config.hydra.overrides.task)):
                (hydra_output / name).write_text(OmegaConf.to_yaml(node), encoding="utf-8")
        self.hydra_context.callbacks.on_job_start(config=sweep_config, task_function=self.task_function)
        return ret, output_dir.resolve()


__all__: list[Any] = ["VectorizedLauncher"]
