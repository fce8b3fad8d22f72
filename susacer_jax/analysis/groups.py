"""Runs grouped into the report's settings, and every number the report shows of a group: no file is written and
no text is laid out here (``susacer_jax.report`` turns these rows into tables, figures and pages).

- grouping: :class:`GroupKey` (env, backend, algo, E0, T_E, time scale, and the setting that tells a sweep's
  points apart), :func:`group_runs` in table order, :func:`algo_defaults` (the defaults a run folder from before an
  option existed ran with);
- the paper's numbers: :func:`load_reference` (the shipped ``susacer_jax/reference/paper_results.csv``),
  :func:`paper_result` and :func:`paper_ablation`;
- a group's numbers: :class:`GroupStats` (:func:`group_stats`: the runs aligned on their common grid, per-run final
  result and AULC, the notes) and the rows made of them: :func:`table_row` (:data:`TABLE_COLUMNS`),
  :func:`summary_table`, :func:`improvements` (:data:`IMPROVEMENT_COLUMNS`), :func:`schedule_comparisons`
  (:data:`SCHEDULE_COLUMNS`), :func:`time_scale_rows` and :func:`ablation_table`.

The runs come from ``susacer_jax.run.records`` (reading a run folder); this package reads them through
:class:`RunRecord`, the part of a run that grouping and statistics use, since reading a folder applies
``env.time_scale``'s rules (``susacer_jax.time_scale``), a layer above this package.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import json
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import NamedTuple, Protocol

import numpy as np
import yaml

from susacer_jax.analysis import scores, seed_statistics
from susacer_jax.paths import config_group

PAPER_BACKEND = "pybullet"
PYBULLET_IDS = {
    "ant": "AntBulletEnv-v0",
    "halfcheetah": "HalfCheetahBulletEnv-v0",
    "hopper": "HopperBulletEnv-v0",
    "walker2d": "Walker2DBulletEnv-v0",
}
ALGO_ORDER = ("susacer", "acer", "acerac", "sussac", "sac", "ppo")
TABLE_COLUMNS = (
    "env",
    "backend",
    "algo",
    "e0",
    "te",
    "time_scale",
    "setting",
    "runs",
    "steps",
    "final_mean",
    "final_std",
    "aulc_mean",
    "aulc_std",
    "final_iqm",
    "final_iqm_low",
    "final_iqm_high",
    "aulc_iqm",
    "aulc_iqm_low",
    "aulc_iqm_high",
    "seeds",
    "paper_steps",
    "paper_final_mean",
    "paper_final_std",
    "paper_aulc_mean",
    "paper_aulc_std",
    "note",
)


class ReportError(ValueError):
    """Bad input to the report (missing files, columns, keys); the message is one line naming the culprit."""


def config_number(value):
    """Config number as int when whole, float otherwise; None stays None (YAML reads ``3e5`` as a string)."""
    if value is None or isinstance(value, bool):
        return value
    try:
        as_float = float(value)
    except (TypeError, ValueError):
        return value
    return int(as_float) if as_float.is_integer() else as_float


class RunRecord(Protocol):
    """What grouping and statistics read of a run (``susacer_jax.run.records.Run`` is one): ``steps`` [T] on the
    clock of the env's own control step, ``returns`` [T], the config it ran with."""

    path: Path
    config: dict
    steps: np.ndarray
    returns: np.ndarray
    finished: bool

    @property
    def env(self) -> str: ...

    @property
    def backend(self) -> str: ...

    @property
    def algo(self) -> str: ...

    @property
    def e0(self): ...

    @property
    def te(self): ...

    @property
    def seed(self): ...

    @property
    def time_scale(self) -> int: ...

    @property
    def total_timesteps(self) -> int | None: ...


# --- grouping


class GroupKey(NamedTuple):
    env: str
    backend: str
    algo: str
    e0: int | float | None  # as configured (at env.time_scale = k the run held k times as many env steps)
    te: int | float | None
    time_scale: int = 1
    # the settings that tell this group from other runs of its env and algorithm ("algo.normalize_obs=true
    # num_envs=64"): a sweep's points; "" where they all ran alike
    setting: str = ""


def _key_order(key: GroupKey):
    algo_rank = ALGO_ORDER.index(key.algo) if key.algo in ALGO_ORDER else len(ALGO_ORDER)
    unset = -math.inf
    e0 = key.e0 if isinstance(key.e0, int | float) else unset
    te = key.te if isinstance(key.te, int | float) else unset
    return (key.env, key.backend, algo_rank, key.algo, e0, te, key.time_scale, key.setting)


# Settings a run's group is also told apart by where they differ among runs of one env and algorithm (a sweep):
# num_envs and every algo.* field but those the key names already. The seed, the budget and the logging never do.
SETTING_KEYS = ("num_envs",)
SETTING_ALGO_EXCLUDED = ("name", "e0", "te")


ALGO_CONFIG_DIR = config_group("algo")


@functools.cache
def algo_defaults(name: str) -> dict:
    """The package's ``configs/algo/<name>.yaml`` with the files its defaults list names merged under it ({} for no
    such file)."""
    path = ALGO_CONFIG_DIR / f"{name}.yaml"
    if not path.is_file():
        return {}
    node = yaml.safe_load(path.read_text()) or {}
    merged: dict = {}
    for entry in node.pop("defaults", None) or []:
        if isinstance(entry, str) and entry != "_self_":
            merged |= algo_defaults(entry)
    return merged | node


def _settings_of(run: RunRecord) -> dict[str, str]:
    """The run's setting keys as they would be written on the command line (true, [256, 256], 0.25). An algo.*
    key that the run's config lacks takes today's default: a run folder from before an option existed ran as the
    option's default does (every option is added that way), so it groups with the runs at that default."""
    algo = {**algo_defaults(str(run.algo)), **(run.config.get("algo") or {})}
    found = {f"algo.{k}": v for k, v in algo.items() if k not in SETTING_ALGO_EXCLUDED}
    found |= {k: run.config[k] for k in SETTING_KEYS if k in run.config}
    return {k: _setting_text(v) for k, v in found.items()}


def _setting_text(value) -> str:
    """A setting's value as the command line writes it (true, [256, 256], 0.25)."""
    return json.dumps(value) if isinstance(value, bool | list | type(None)) else str(value)


def _varying_settings(runs: Sequence[RunRecord]) -> list[str]:
    """The setting keys that every run has and not all with one value (a key outside today's algo defaults that
    only some run folders have is left out rather than splitting runs that may have run alike)."""
    settings = [_settings_of(run) for run in runs]
    common = set.intersection(*(set(s) for s in settings))
    return sorted(k for k in common if len({s[k] for s in settings}) > 1)


def group_runs(runs: Iterable[RunRecord]) -> dict[GroupKey, list[RunRecord]]:
    """Runs grouped by (env, backend, algo, E0, T_E, time scale, setting), in table order (algos in the paper's
    order); the setting names the values of the SETTING_KEYS and algo.* fields that differ among the runs of one
    env, backend and algorithm."""
    runs = list(runs)
    by_algo: dict[tuple, list[RunRecord]] = {}
    for run in runs:
        by_algo.setdefault((run.env, run.backend, run.algo), []).append(run)
    varying = {key: _varying_settings(members) for key, members in by_algo.items()}
    groups: dict[GroupKey, list[RunRecord]] = {}
    for run in runs:
        settings = _settings_of(run)
        setting = " ".join(f"{k}={settings[k]}" for k in varying[(run.env, run.backend, run.algo)])
        key = GroupKey(run.env, run.backend, run.algo, run.e0, run.te, run.time_scale, setting)
        groups.setdefault(key, []).append(run)
    return {key: groups[key] for key in sorted(groups, key=_key_order)}


# --- paper numbers


@functools.cache
def load_reference(name: str = "paper_results.csv") -> tuple[dict, ...]:
    """Rows of a shipped reference table (``susacer_jax/reference/<name>``; ``#`` lines are comments)."""
    text = (resources.files("susacer_jax") / "reference" / name).read_text()
    lines = [line for line in text.splitlines() if line.strip() and not line.startswith("#")]
    return tuple(csv.DictReader(lines))


class PaperResult(NamedTuple):
    final_mean: float
    final_std: float
    aulc_mean: float
    aulc_std: float


def paper_result(key: GroupKey) -> tuple[PaperResult | None, str | None]:
    """The paper's numbers for a group, and a note when there are none for a SusACER setting.

    acer/sac/ppo: the ``results`` row of the env. susacer: the ``results`` row if (E0, T_E) are the paper's
    best for the env, else the ``ablation`` row with the same (E0, T_E), else none.
    """
    env_id = PYBULLET_IDS.get(key.env, key.env)
    rows = [r for r in load_reference() if r["algo"] == key.algo and r["env"] == env_id]

    def same_setting(row):
        return config_number(row["E0"]) == key.e0 and config_number(row["T_E"]) == key.te

    if key.algo == "susacer":
        rows = [r for r in rows if same_setting(r)]
    chosen = [r for r in rows if r["table"] == "results"] or [r for r in rows if r["table"] == "ablation"]
    if not chosen:
        missing = key.algo == "susacer" and env_id in PYBULLET_IDS.values()
        return None, (f"no paper run with E0={key.e0}, T_E={key.te}" if missing else None)
    row = chosen[0]
    values = (row["result_mean"], row["result_std"], row["aulc_mean"], row["aulc_std"])
    return PaperResult(*map(float, values)), None


SETTING_NAME = re.compile(r"(?:^|\s)([\w.]+)=")
PROTOCOL_CONFIG_DIR = config_group("protocol")
EXPERIMENT_CONFIG_DIR = config_group("experiment")


@functools.cache
def _yaml_file(path: Path) -> dict:
    return (yaml.safe_load(path.read_text()) or {}) if path.is_file() else {}


def paper_setting_value(env: str, algo: str, name: str):
    """The value the paper's protocol gives a setting key (``algo.<field>`` or ``num_envs``): the protocol file
    ``configs/protocol/paper_<env>_<algo>.yaml`` where it names the field, else the algorithm's default (the
    protocol keeps it); ``num_envs`` from ``configs/experiment/paper_<env>.yaml``. None where neither says."""
    if name.startswith("algo."):
        field = name.removeprefix("algo.")
        protocol = _yaml_file(PROTOCOL_CONFIG_DIR / f"paper_{env}_{algo}.yaml")
        return protocol[field] if field in protocol else algo_defaults(algo).get(field)
    return _yaml_file(EXPERIMENT_CONFIG_DIR / f"paper_{env}.yaml").get(name)


def _same_setting_value(written: str, value) -> bool:
    """A setting as ``_settings_of`` writes it against a config value (numbers compared as numbers: YAML reads 1e-5
    as a string and 1.0e-5 as a float)."""
    if not isinstance(value, bool | list | type(None)):
        try:
            return float(written) == float(value)
        except (TypeError, ValueError):
            pass
    return written == _setting_text(value)


def is_paper_setting(key: GroupKey, run: RunRecord) -> bool:
    """Whether every setting that tells this group apart (``key.setting``) has the paper protocol's value: a sweep
    point off it (pink noise beside the paper's white-noise SAC, say) is not the paper's run and gets no paper
    numbers."""
    settings = _settings_of(run)
    return all(_same_setting_value(settings[name], paper_setting_value(key.env, key.algo, name))
               for name in SETTING_NAME.findall(key.setting) if name in settings)


# --- statistics


@dataclass(frozen=True, eq=False)
class GroupStats:
    """A group's numbers, shared by table and plots: ``values`` [R, T] on the common grid ``steps`` [T]."""

    key: GroupKey
    runs: tuple[RunRecord, ...]
    steps: np.ndarray
    values: np.ndarray
    finals: np.ndarray
    aulcs: np.ndarray
    paper: PaperResult | None
    notes: tuple[str, ...]

    @property
    def label(self) -> str:
        scale = f" k={self.key.time_scale}" if self.key.time_scale > 1 else ""
        scale += f" {self.key.setting}" if self.key.setting else ""
        if self.key.e0 is None and self.key.te is None:
            return self.key.algo + scale
        return f"{self.key.algo} E0={self.key.e0} T_E={self.key.te}{scale}"


def _coarser_than(run: RunRecord, interval: int | None) -> bool:
    """Whether a run evaluated less often than ``interval`` somewhere (subsampling would move its steps)."""
    return bool(interval) and run.steps.size > 1 and int(np.diff(run.steps).max()) > interval


def _curve_of(run: RunRecord, interval: int | None) -> tuple[np.ndarray, np.ndarray]:
    """The run's curve, subsampled to the ``interval`` grid if given (and the run evaluated as often)."""
    if not interval or _coarser_than(run, interval):
        return run.steps, run.returns
    return scores.to_paper_grid(run.steps, run.returns, interval)


def _run_name(run: RunRecord) -> str:
    return f"seed {run.seed}" if run.seed is not None else run.path.name


def reached(run: RunRecord, budget: int | None) -> bool:
    """Whether a run has evaluated at ``budget`` env steps or later (always, without a budget)."""
    return budget is None or int(run.steps[-1]) >= budget


def _cut(curve: tuple[np.ndarray, np.ndarray], budget: int | None) -> tuple[np.ndarray, np.ndarray]:
    steps, returns = curve
    if budget is None:
        return steps, returns
    keep = steps <= budget
    return steps[keep], returns[keep]


def group_stats(key: GroupKey, runs: Sequence[RunRecord], interval: int | None = None,
                budget: int | None = None) -> GroupStats:
    """Align a group's runs on their common grid and compute per-run final result and AULC, plus notes.

    With ``budget``, every run's curve ends at that step: a run extended past it counts as the run it was there
    (its first evaluations are those of the shorter run), and runs that have not reached it are left to the caller
    (``reached``)."""
    curves = [_cut(_curve_of(run, interval), budget) for run in runs]
    try:
        steps, values = scores.align_runs(*zip(*curves, strict=True))
    except ValueError as error:
        raise ReportError(f"{key.env}/{key.algo}: {error} ({', '.join(str(r.path) for r in runs)})") from None
    notes = []
    for run in runs:
        if not run.finished and budget is None:
            of = f" of {run.total_timesteps}" if run.total_timesteps is not None else " (no summary.json)"
            notes.append(f"{_run_name(run)} cut short at {run.steps[-1]}{of}")
    coarse = [_run_name(run) for run in runs if _coarser_than(run, interval)]
    if coarse:
        notes.append(f"not subsampled to {interval} steps (evaluated less often): {', '.join(coarse)}")
    if len({int(s[-1]) for s, _ in curves}) > 1:
        notes.append(f"all runs compared at step {steps[-1]} (the shortest run's last step)")
    if any(len(s[s <= steps[-1]]) != len(steps) for s, _ in curves):
        notes.append(f"on the {len(steps)} evaluation steps common to all runs")
    # The paper's numbers stand beside runs of the paper's own envs only (PyBullet), and always with their budget.
    paper_setting = (key.backend == PAPER_BACKEND and key.time_scale == 1  # the paper ran the envs' own step only
                     and is_paper_setting(key, runs[0]))
    paper, paper_note = paper_result(key) if paper_setting else (None, None)
    if paper_note:
        notes.append(paper_note)
    if paper is not None and steps[-1] != scores.PAPER_TOTAL_TIMESTEPS and budget is None:
        # (a table per budget says the paper's budget once, above the paper's table)
        notes.append(f"paper numbers are at {scores.PAPER_TOTAL_TIMESTEPS} steps")
    finals = np.array([scores.final_result(steps, v) for v in values])
    aulcs = np.array([scores.aulc(steps, v) for v in values])
    return GroupStats(key, tuple(runs), steps, values, finals, aulcs, paper, tuple(notes))


def summary_table(groups: dict[GroupKey, Sequence[RunRecord]], interval: int | None = None) -> list[dict]:
    """One row per group with :data:`TABLE_COLUMNS` (numbers as floats/ints; missing values None)."""
    return [table_row(group_stats(key, runs, interval)) for key, runs in groups.items()]


def _nan_to_none(value: float) -> float | None:
    return None if value is None or math.isnan(value) else float(value)


def table_row(stats: GroupStats) -> dict:
    final_mean, final_std = scores.mean_std_over_runs(stats.finals)
    aulc_mean, aulc_std = scores.mean_std_over_runs(stats.aulcs)
    final_low, final_high = seed_statistics.iqm_interval(stats.finals)
    aulc_low, aulc_high = seed_statistics.iqm_interval(stats.aulcs)
    paper = stats.paper or PaperResult(None, None, None, None)
    return {
        **stats.key._asdict(),
        "runs": len(stats.runs),
        "steps": int(stats.steps[-1]),
        "final_mean": float(final_mean),
        "final_std": float(final_std),
        "aulc_mean": float(aulc_mean),
        "aulc_std": float(aulc_std),
        "final_iqm": float(seed_statistics.iqm(stats.finals)),
        "final_iqm_low": _nan_to_none(final_low),
        "final_iqm_high": _nan_to_none(final_high),
        "aulc_iqm": float(seed_statistics.iqm(stats.aulcs)),
        "aulc_iqm_low": _nan_to_none(aulc_low),
        "aulc_iqm_high": _nan_to_none(aulc_high),
        "seeds": " ".join(str(run.seed) for run in stats.runs),
        "paper_steps": scores.PAPER_TOTAL_TIMESTEPS if stats.paper is not None else None,
        "paper_final_mean": paper.final_mean,
        "paper_final_std": paper.final_std,
        "paper_aulc_mean": paper.aulc_mean,
        "paper_aulc_std": paper.aulc_std,
        "note": "; ".join(stats.notes),
    }


# --- budgets: what each exploration member gains over its white baseline

IMPROVEMENT_COLUMNS = ("env", "backend", "time_scale", "setting", "budget", "algo", "member", "baseline",
                       "baseline_setting", "runs", "baseline_runs", "final_poi", "final_poi_low", "final_poi_high",
                       "aulc_poi", "aulc_poi_low", "aulc_poi_high", "final_mean", "final_baseline_mean",
                       "aulc_mean", "aulc_baseline_mean",
                       *(f"{name}_welch_{part}" for name in ("final", "aulc")
                         for part in ("gap", "p_ahead", "p_behind", "detectable")))
# The temporally-correlated exploration family, each member against its white baseline: an algorithm with sustain
# or autocorrelated noise against the plain algorithm of the same learner (same setting), and coloured noise
# (algo.noise_beta > 0) against the same algorithm and setting with white noise (algo.noise_beta=0).
IMPROVEMENT_PAIRS = (("susacer", "acer", "sustained"), ("sussac", "sac", "sustained"),
                     ("acerac", "acer", "autocorrelated"))
COLOURED = re.compile(r"(?:^| )algo\.noise_beta=([^ ]+)")
MEMBER_ORDER = ("sustained", "autocorrelated", "coloured")
PLAIN_LEARNER = {member_algo: plain for member_algo, plain, _ in IMPROVEMENT_PAIRS}


def noise_colour(setting: str) -> tuple[float, str]:
    """(beta, the rest of the setting): a group's algo.noise_beta as its setting names it (0: white, also where the
    setting does not name it) and its other settings."""
    found = COLOURED.search(setting)
    beta = float(found.group(1)) if found else 0.0
    return beta, COLOURED.sub("", setting).strip()


def _coloured_settings(by_key: dict, place: tuple, learner: str, colour: tuple[float, str]) -> list[str]:
    """The settings of ``learner``'s groups at ``place`` (env, backend, k) with this noise colour (``noise_colour``);
    a setting may name a noise_beta that another algorithm's does not, where only this learner's runs differ in it."""
    return [setting for (*at, setting, algo) in by_key if (*at, algo) == (*place, learner)
            and noise_colour(setting) == colour]


def improvements(stats: Sequence[GroupStats], budget: int, thresholds: Sequence[float] = ()) -> list[dict]:
    """Per env and k, the probability that a run of each exploration member beats a run of its white baseline
    (final result and AULC; ``IMPROVEMENT_PAIRS``, ``noise_colour``), with percentile-bootstrap 95% intervals
    (each group's runs resampled on their own), and Welch's t-test beside it (``seed_statistics.welch_summary``:
    the gap between the means, a one-sided p-value each way, the gap these spreads could detect). Per threshold
    R of ``thresholds``, how soon each run first evaluates at R or above (``scores.steps_to_reach``; inf where it
    never does within the budget) and P(a member's run gets there sooner than a baseline run), the paper's "learns
    faster" made one number: ``reach`` maps R to ``(member's steps [R_m], baseline's steps [R_b], P, low, high)``."""
    by_key = {(s.key.env, s.key.backend, s.key.time_scale, s.key.setting, s.key.algo): s for s in stats}
    rows = []
    for (env, backend, k, setting, algo), ours in by_key.items():
        place = (env, backend, k)
        colour = noise_colour(setting)
        # the plain learner with the same noise and other settings
        baselines = [(plain, other, member) for member_algo, plain, member in IMPROVEMENT_PAIRS if algo == member_algo
                     for other in _coloured_settings(by_key, place, plain, colour)]
        beta, rest = colour
        if beta > 0:  # against the same algorithm's white-noise runs with the same other settings
            baselines += [(algo, other, "coloured") for other in _coloured_settings(by_key, place, algo, (0.0, rest))]
        for plain, plain_setting, member in baselines:
            theirs = by_key.get((env, backend, k, plain_setting, plain))
            if theirs is None:
                continue
            row = {"env": env, "backend": backend, "time_scale": k, "setting": setting, "budget": budget, "algo": algo,
                   "member": member, "baseline": plain, "baseline_setting": plain_setting,
                   **compare_groups(ours, theirs)}
            row["reach"] = {threshold: _sooner(ours, theirs, threshold) for threshold in thresholds}
            rows.append(row)
    return sorted(rows, key=_improvement_order)


def compare_groups(ours: GroupStats, theirs: GroupStats) -> dict:
    """One group's runs against another's, on the final result and on AULC: the runs, both means, P(a run of ours
    beats a run of theirs) with its percentile-bootstrap 95% interval (each group's runs resampled on their own),
    and Welch's t beside it (``seed_statistics.welch_summary``: the gap, a one-sided p-value each way, the gap these
    spreads could detect). Keys as in ``IMPROVEMENT_COLUMNS``."""
    row = {"runs": len(ours.runs), "baseline_runs": len(theirs.runs)}
    for name, x, y in (("final", ours.finals, theirs.finals), ("aulc", ours.aulcs, theirs.aulcs)):
        low, high = seed_statistics.improvement_interval(x, y)
        row |= {f"{name}_mean": float(np.mean(x)), f"{name}_baseline_mean": float(np.mean(y)),
                f"{name}_poi": float(seed_statistics.probability_of_improvement(x, y)),
                f"{name}_poi_low": _nan_to_none(low), f"{name}_poi_high": _nan_to_none(high)}
        # Welch's t beside P: a secondary test, with the gap these runs' spreads could detect
        row |= {f"{name}_welch_{part}": _nan_to_none(value)
                for part, value in seed_statistics.welch_summary(x, y).items()}
    return row


# --- schedules that choose themselves (algo.schedule): each against ACER and against the best fixed schedule

SCHEDULE = re.compile(r"(?:^| )algo\.schedule=([^ ]+)")
FIXED_SCHEDULE = "linear"
SCHEDULE_COLUMNS = ("env", "backend", "time_scale", "setting", "budget", "group", "schedule", "baseline",
                    "baseline_group", "best_by", *IMPROVEMENT_COLUMNS[IMPROVEMENT_COLUMNS.index("runs"):])


def schedule_of(setting: str) -> tuple[str, str]:
    """(the schedule, the rest of the setting): a SusACER group's algo.schedule as its setting names it (linear,
    the fixed one, where the setting does not name it) and its other settings."""
    found = SCHEDULE.search(setting)
    return (found.group(1) if found else FIXED_SCHEDULE), SCHEDULE.sub("", setting).strip()


def schedule_comparisons(stats: Sequence[GroupStats], budget: int) -> list[dict]:
    """Where SusACER ran with a schedule other than the fixed (linear) one at a place (env, backend, k, other
    settings): every SusACER group there against ACER's group (baseline ``acer``), and each other schedule against
    the best fixed one, the linear group (of any E_0, T_E) with the highest mean, chosen on each measure on its own
    (baseline ``best fixed``; ``best_by`` names the measures it was chosen on: one row where the final result and
    AULC choose the same group, a row each where not). The best fixed group is chosen on the same runs it is
    compared on, which favours it: a schedule level with it is level with the best of the grid as run. Each place
    in the groups' order; rows as in ``compare_groups``."""
    places: dict[tuple, dict[str, list[GroupStats]]] = {}
    for s in stats:
        if s.key.algo not in ("susacer", "acer"):
            continue
        schedule, rest = schedule_of(s.key.setting) if s.key.algo == "susacer" else ("", s.key.setting)
        place = places.setdefault((s.key.env, s.key.backend, s.key.time_scale, rest), {})
        place.setdefault("acer" if s.key.algo == "acer" else schedule, []).append(s)
    rows = []
    for (env, backend, k, rest), by_schedule in places.items():
        chosen = [name for name in by_schedule if name not in ("acer", FIXED_SCHEDULE)]
        if not chosen:
            continue
        at = {"env": env, "backend": backend, "time_scale": k, "setting": rest, "budget": budget}
        susacer = [(name, s) for name, members in by_schedule.items() if name != "acer" for s in members]
        for acer in by_schedule.get("acer", []):
            rows += [{**at, "group": s.label, "schedule": name, "baseline": "acer", "baseline_group": acer.label,
                      "best_by": "", **compare_groups(s, acer)} for name, s in susacer]
        fixed = by_schedule.get(FIXED_SCHEDULE, [])
        if not fixed:
            continue
        best = {}  # the best fixed group -> the measures it is best on
        for name, measure in (("final", "finals"), ("aulc", "aulcs")):
            top = max(fixed, key=lambda s: float(np.mean(getattr(s, measure))))
            best.setdefault(top.label, (top, []))[1].append(name)
        for name in chosen:
            for s in by_schedule[name]:
                rows += [{**at, "group": s.label, "schedule": name, "baseline": "best fixed", "baseline_group": label,
                          "best_by": ", ".join(measures), **compare_groups(s, top)}
                         for label, (top, measures) in best.items()]
    return rows


def _sooner(ours: GroupStats, theirs: GroupStats, threshold: float) -> tuple:
    """(ours' steps to reach ``threshold`` per run, theirs', P(ours sooner), its 95% interval)."""
    x, y = (np.array([scores.steps_to_reach(s.steps, v, threshold) for v in s.values]) for s in (ours, theirs))
    low, high = seed_statistics.improvement_interval(-x, -y)  # fewer steps is better; two "never"s tie
    return x, y, float(seed_statistics.probability_of_improvement(-x, -y)), _nan_to_none(low), _nan_to_none(high)


def _improvement_order(row: dict):
    """Each place (env, backend, k) together; within it the ACER family, then the SAC family (the plain learner of
    each member), sustained before autocorrelated before coloured."""
    learner = PLAIN_LEARNER.get(row["algo"], row["algo"]) if row["member"] == "coloured" else row["baseline"]
    rank = ALGO_ORDER.index(learner) if learner in ALGO_ORDER else len(ALGO_ORDER)
    return (row["env"], row["backend"], row["time_scale"], rank, MEMBER_ORDER.index(row["member"]), row["setting"],
            row["algo"])


# --- time scales (env.time_scale): the same task at k times finer control


def by_setting(stats: Sequence[GroupStats]) -> list[list[GroupStats]]:
    """The groups of each setting (a group key but its time scale), each list ordered by k."""
    settings: dict[GroupKey, list[GroupStats]] = {}
    for s in stats:
        settings.setdefault(s.key._replace(time_scale=1), []).append(s)
    return [sorted(members, key=lambda m: m.key.time_scale) for members in settings.values()]


def time_scale_rows(stats: Sequence[GroupStats]) -> list[dict]:
    """Table rows (``table_row``) of the settings with runs at two or more k: ordered by setting, then k."""
    return [table_row(m) for members in by_setting(stats) if len(members) > 1 for m in members]


# --- ablation (E0 x T_E)

ABLATION_COLUMNS = TABLE_COLUMNS


def paper_ablation(key: GroupKey) -> PaperResult | None:
    """The paper's ``ablation`` row for (env, E0, T_E) of a SusACER group, if there is one."""
    env_id = PYBULLET_IDS.get(key.env, key.env)
    for row in load_reference():
        if (row["table"], row["algo"], row["env"]) == ("ablation", "susacer", env_id) and (
            config_number(row["E0"]) == key.e0 and config_number(row["T_E"]) == key.te
        ):
            return PaperResult(*map(float, (row["result_mean"], row["result_std"], row["aulc_mean"], row["aulc_std"])))
    return None


def ablation_table(stats: Sequence[GroupStats]) -> list[dict]:
    """One row per (env, backend, algo, E0, T_E) with :data:`ABLATION_COLUMNS`; paper numbers: ``ablation`` rows."""
    rows = []
    for s in stats:
        paper = paper_ablation(s.key) if s.key.algo == "susacer" else None
        notes = [n for n in s.notes if not n.startswith("no paper run with")]
        if paper is None and s.key.env in PYBULLET_IDS and s.key.algo == "susacer":
            notes.append(f"not in the paper's ablation grid (E0={s.key.e0}, T_E={s.key.te})")
        row = table_row(dataclasses.replace(s, paper=paper, notes=tuple(notes)))
        rows.append(row)
    return rows
