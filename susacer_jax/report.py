"""Turn run folders into paper-style tables and learning-curve plots.

    python -m susacer_jax.report RUN_DIR [RUN_DIR ...] [--out DIR] [--interval N]
    python -m susacer_jax.report --ablation RUN_DIR [RUN_DIR ...] [--out DIR] [--interval N]
    python -m susacer_jax.report RUN_DIR --budget N [--threshold RETURN ...] [--page FILE]

Each RUN_DIR is a run folder (``config.yaml``, ``evaluations.csv`` and, once finished, ``summary.json``) or
any folder above run folders (a Hydra multirun folder, ``outputs/``): folders holding an ``evaluations.csv``
are found recursively. Runs are grouped by (env, backend, algo, E0, T_E); the seeds of a group are its runs.
Written to --out (default ``./report``): ``results.csv``, ``results.md``, one ``curves_<env>.png`` per env.

Metrics are those of :mod:`susacer_jax.analysis.scores` (final result = last evaluation; AULC = average return over
training, trapezoid rule; mean ± population std over runs). The runs of a group are compared on one grid:
the steps all of them evaluated, up to the shortest run's last step. ``--interval N`` first subsamples each
run to an N-step grid the way the paper's ``visualise.py`` does (last evaluation of each (t − N, t], at t).

The paper's numbers (PyBullet, 3e6 steps) come from the shipped ``susacer_jax/reference/paper_results.csv``;
they stand beside a group of the env's own control step whose telling settings are the paper protocol's
(``groups.is_paper_setting``: pink-noise SAC gets none, the paper's SAC was white).

``--ablation`` turns a SusACER sweep over E0 × T_E (e.g. ``python -m susacer_jax.train -m +sweep=ablation``)
into the paper's ablation table: the same groups and numbers (:func:`group_stats`), laid out on an (E0, T_E)
grid per env beside the paper's ``ablation`` rows. Written: ``ablation.csv`` (one row per (env, E0, T_E)),
``ablation.md`` (per env an E0 × T_E grid of final result and one of AULC, ours and the paper's) and one
``ablation_<env>.png`` per env (heat map of the final result, cells annotated with mean ± std and the paper's).
Runs of algorithms without a schedule (acer, sac, ppo) are left out of an ablation, with a warning.

Reading run folders is ``susacer_jax.run.records``; grouping runs, the paper's numbers and every number of a group
(the rows of each table) are ``susacer_jax.analysis.groups``. This module lays those rows out: the markdown
tables, the figures, the files and the results page, and the command line.
"""

from __future__ import annotations

import argparse
import functools
import re
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from susacer_jax.analysis import scores, seed_statistics
from susacer_jax.analysis.groups import (
    ABLATION_COLUMNS,
    IMPROVEMENT_COLUMNS,
    SCHEDULE_COLUMNS,
    TABLE_COLUMNS,
    GroupStats,
    ReportError,
    ablation_table,
    by_setting,
    group_runs,
    group_stats,
    improvements,
    reached,
    schedule_comparisons,
    table_row,
    time_scale_rows,
)
from susacer_jax.figures import figure, finish_axes, write_png
from susacer_jax.files import csv_text, write_atomic
from susacer_jax.run.records import (
    ENV_COLUMN_PREFIX,
    RETURN,
    NoEvaluationsError,
    Run,
    campaign_budgets,
    find_runs,
    load_run,
)

# --- tables and curves


def _pm(mean, std) -> str:
    """``3427 ± 244`` (one decimal below 100 in magnitude); blank when missing."""
    if mean is None:
        return ""
    digits = 0 if abs(mean) >= 100 else 1
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def _interval_text(value, low, high) -> str:
    if value is None:
        return ""
    digits = 0 if abs(value) >= 100 else 1
    if low is None:
        return f"{value:.{digits}f}"
    return f"{value:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def _cells(cells) -> str:
    return "| " + " | ".join("" if c is None else str(c).replace("|", "\\|") for c in cells) + " |"


def results_table(rows: list[dict]) -> list[str]:
    """Markdown lines: our numbers, one row per group (no paper numbers: they are at another budget)."""
    scaled = any(r["time_scale"] > 1 for r in rows)  # a column for k only where some run has k > 1
    swept = any(r["setting"] for r in rows)  # and one for the settings where runs of an algorithm differ
    head = ["env", "backend", "algo", "E0", "T_E", *(["k"] if scaled else []), *(["setting"] if swept else []),
            "seeds", "steps",
            "final, mean ± std", "final, IQM [95% CI]", "AULC, mean ± std", "AULC, IQM [95% CI]", "note"]
    lines = [_cells(head), "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        lines.append(_cells([
            r["env"], r["backend"], r["algo"], r["e0"], r["te"], *([r["time_scale"]] if scaled else []),
            *([r["setting"]] if swept else []), r["seeds"],
            r["steps"],
            _pm(r["final_mean"], r["final_std"]),
            _interval_text(r["final_iqm"], r["final_iqm_low"], r["final_iqm_high"]),
            _pm(r["aulc_mean"], r["aulc_std"]),
            _interval_text(r["aulc_iqm"], r["aulc_iqm_low"], r["aulc_iqm_high"]),
            r["note"],
        ]))
    return lines


def paper_table(rows: list[dict]) -> list[str]:
    """Markdown lines: the paper's numbers for the groups that have them, labelled with the paper's budget."""
    with_paper = [r for r in rows if r["paper_final_mean"] is not None]
    if not with_paper:
        return []
    head = ["env", "algo", "E0", "T_E", "paper steps", "paper final, mean ± std", "paper AULC, mean ± std"]
    lines = [_cells(head), "|" + "|".join("---" for _ in head) + "|"]
    for r in with_paper:
        lines.append(_cells([r["env"], r["algo"], r["e0"], r["te"], r["paper_steps"],
                             _pm(r["paper_final_mean"], r["paper_final_std"]),
                             _pm(r["paper_aulc_mean"], r["paper_aulc_std"])]))
    return lines


STATISTICS_NOTE = (
    "Final result = the last evaluation's mean return; AULC = the average evaluation return over training "
    "(trapezoid rule). Mean ± std over runs (population std), and the interquartile mean (IQM) with a "
    "percentile-bootstrap 95% interval over runs (scipy.stats.bootstrap, 2000 resamples; with 3 runs the IQM is "
    "the mean and the interval is coarse)."
)


def _markdown(rows: list[dict], interval: int | None) -> str:
    grid = f"each run subsampled to every {interval} steps" if interval else "each run's own evaluations"
    lines = [DEFAULT_TITLE, "", STATISTICS_NOTE, f"Grid: {grid}; a group's runs are compared on the steps they all "
             "reached.", "", *results_table(rows)]
    paper = paper_table(rows)
    if paper:
        lines += ["", "The paper's numbers for the same settings, at the paper's budget (not the one above):", "",
                  *paper]
    return "\n".join(lines) + "\n"


X_AXES = ("steps", "seconds", "per_env", "updates", "wall")
X_LABELS = {"seconds": "simulated seconds", "per_env": "env steps per environment",
            "updates": "gradient steps (updates)", "wall": "wall-clock seconds (mean over the group's runs)"}


def _along(s: GroupStats, x: str) -> np.ndarray:
    """A group's evaluation grid on the x axis ``x`` (X_AXES): its steps, simulated seconds, a sustain schedule's
    clock (``per_env``, ``updates``: Run.clock), which all of the group's runs must read alike, or the wall time."""
    if x == "steps":
        return s.steps
    if x == "seconds":
        return s.steps * _seconds_per_step(s)
    if x == "wall":
        return _wall_seconds(s)
    readings = [run.clock(x, s.steps) for run in s.runs]
    if any(not np.array_equal(readings[0], other) for other in readings[1:]):
        raise ReportError(f"{s.label}: its runs read the {x} clock differently (num_envs or the replay ratio differ)")
    return readings[0]


def _wall_seconds(s: GroupStats) -> np.ndarray:
    """The mean over a group's runs of the wall-clock seconds each took to reach each step of the group's grid
    (metrics.csv's wall_s; the points of one vectorised program share theirs)."""
    walls = []
    for run in s.runs:
        if run.wall is None:
            raise ReportError(f"{run.path}: no metrics.csv with wall_s; draw it with --x steps")
        wall = np.interp(s.steps, run.steps, run.wall)
        if np.isnan(wall).any():
            raise ReportError(f"{run.path}: metrics.csv ends before evaluations.csv; its wall time is not known there")
        walls.append(wall)
    return np.mean(walls, axis=0)


def _seconds_per_step(s: GroupStats) -> float:
    """The simulated seconds per step of a group's clock, from its runs' ``seconds`` column."""
    dts = {run.dt for run in s.runs}
    if None in dts:
        missing = next(run for run in s.runs if run.dt is None)
        raise ReportError(f"{missing.path}: evaluations.csv has no seconds column; draw it with --x steps")
    return float(np.mean(list(dts)))


def plot_env(env: str, stats: Sequence[GroupStats], path: Path, title: str | None = None, x: str = "steps") -> Path:
    """Learning curves of one env: the mean over runs per group with the bootstrap 95% interval of the mean as
    a band; the paper's final results, where the runs are of the paper's own env, as labelled horizontal lines
    (they are at 3e6 steps, whatever the x axis shows). ``x``: one of X_AXES (``_along``). Runs ``measuring``
    an env_<name> column draw that column (and no paper lines)."""
    measure = stats[0].runs[0].measure
    fig = figure(8, 5)
    ax = fig.add_subplot()
    backends = sorted({s.key.backend for s in stats})
    for s in stats:
        label = s.label + (f" [{s.key.backend}]" if len(backends) > 1 else "") + f" (n={len(s.runs)})"
        mean = s.values.mean(axis=0)
        along = _along(s, x)
        (line,) = ax.plot(along, mean, label=label, marker="." if len(s.steps) < 30 else None)
        low, high = seed_statistics.mean_interval_band(s.values)
        if len(s.runs) > 1:
            ax.fill_between(along, low, high, color=line.get_color(), alpha=0.2, linewidth=0)
        if s.paper is not None and measure == RETURN:
            ax.axhline(s.paper.final_mean, color=line.get_color(), linestyle="--", linewidth=1,
                       label=f"{s.label}: paper final at {scores.PAPER_TOTAL_TIMESTEPS:.0e} steps")
    scaled = any(s.key.time_scale > 1 for s in stats)
    if x in X_LABELS:
        ax.set_xlabel(X_LABELS[x])
    else:
        ax.set_xlabel("steps of the env's own control step (simulated time / its dt)" if scaled else
                      "environment steps")
    ax.set_ylabel("evaluation return (mean over episodes)" if measure == RETURN else
                  f"{measure[len(ENV_COLUMN_PREFIX):]} per step in evaluation (mean over episodes)")
    finish_axes(ax, title or f"{env} ({', '.join(backends)}): mean over runs, 95% bootstrap interval")
    return write_png(fig, path)


def write_report(runs: Sequence[Run], out_dir, interval: int | None = None, x: str = "steps") -> dict[str, Path]:
    """Write results.csv, results.md and curves_<env>.png into ``out_dir``; returns {file name: path}."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stats = [group_stats(key, group, interval) for key, group in group_runs(runs).items()]
    rows = [table_row(s) for s in stats]
    written = {
        "results.csv": write_atomic(out / "results.csv", csv_text(TABLE_COLUMNS, rows)),
        "results.md": write_atomic(out / "results.md", _markdown(rows, interval)),
    }
    for env in dict.fromkeys(s.key.env for s in stats):
        name = _png_name("curves", env, None)
        written[name] = plot_env(env, [s for s in stats if s.key.env == env], out / name, x=x)
    return written


def write_curves(runs: Sequence[Run], column: str, out_dir, interval: int | None = None, x: str = "steps",
                 budget: int | None = None) -> dict[str, Path]:
    """``<column>_<env>.png`` per env: the curves of one env_<name> column of evaluations.csv (``--y``: forward
    velocity, PyBullet's progress, ...), drawn as the return's curves are; ``budget`` cuts them there."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    measured = [run.measuring(column) for run in runs if reached(run, budget)]
    if not measured:
        raise ReportError(f"no run reached {budget} steps")
    stats = [group_stats(key, group, interval, budget) for key, group in group_runs(measured).items()]
    written = {}
    for env in dict.fromkeys(s.key.env for s in stats):
        name = _png_name(column, env, budget)
        written[name] = plot_env(env, [s for s in stats if s.key.env == env], out / name, x=x)
    return written


# --- budgets: a table per budget and the results page


def improvement_table(rows: list[dict]) -> list[str]:
    """The exploration family, a row per member against its white baseline (``improvements``' rows, each place
    together): the two groups' mean final result and AULC, and P(a member's run beats a baseline run) on each."""
    head = ["env", "budget", "algo (member) over baseline", "runs", "final, mean: algo, baseline", "final: P [95% CI]",
            "AULC, mean: algo, baseline", "AULC: P [95% CI]"]
    lines = [_cells(head), "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        lines.append(_cells([f"{r['env']} ({r['backend']}{_place_text(r)})", r["budget"],
                             f"{r['algo']} ({r['member']}) over {_baseline_text(r)}",
                             f"{r['runs']} vs {r['baseline_runs']}",
                             _means_text(r, "final"), _poi_text(r, "final"),
                             _means_text(r, "aulc"), _poi_text(r, "aulc")]))
    return lines


def _means_text(row: dict, name: str) -> str:
    return f"{row[f'{name}_mean']:.0f}, {row[f'{name}_baseline_mean']:.0f}"


def welch_table(rows: list[dict], pair=None) -> list[str]:
    """Welch's t beside each improvement row (or schedule row): the gap between the means, its one-sided p-values
    (the member ahead; behind) and the smallest true gap the test at 5% finds with 80% power given these runs'
    spreads. ``pair(row)`` names the two groups (default: the member's algo against its baseline)."""
    pair = pair or (lambda r: f"{r['algo']} against {_baseline_text(r)}")
    head = ["env", "budget", "algo against baseline", "runs", "final: gap (p ahead, p behind)", "final: detectable",
            "AULC: gap (p ahead, p behind)", "AULC: detectable"]
    lines = [_cells(head), "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        cells = []
        for name in ("final", "aulc"):
            gap, ahead, behind, detectable = (r[f"{name}_welch_{part}"]
                                               for part in ("gap", "p_ahead", "p_behind", "detectable"))
            cells += [f"{gap:+.0f}" + ("" if ahead is None else f" ({ahead:.3f}, {behind:.3f})"),
                      "" if detectable is None else f"{detectable:.0f}"]
        lines.append(_cells([f"{r['env']} ({r['backend']}{_place_text(r)})", r["budget"],
                             pair(r), f"{r['runs']} vs {r['baseline_runs']}", *cells]))
    return lines


def schedule_table(rows: list[dict]) -> list[str]:
    """Schedules that choose themselves (``schedule_comparisons``' rows): each SusACER group against ACER and the
    other schedules against the best fixed one, with both groups' means and P on each measure."""
    head = ["env", "budget", "SusACER against", "runs", "final, mean: SusACER, baseline", "final: P [95% CI]",
            "AULC, mean: SusACER, baseline", "AULC: P [95% CI]"]
    lines = [_cells(head), "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        lines.append(_cells([f"{r['env']} ({r['backend']}{_place_text(r)})", r["budget"], _schedule_pair(r),
                             f"{r['runs']} vs {r['baseline_runs']}", _means_text(r, "final"), _poi_text(r, "final"),
                             _means_text(r, "aulc"), _poi_text(r, "aulc")]))
    return lines


def _schedule_pair(row: dict) -> str:
    if row["baseline"] == "acer":
        return f"{row['group']} against {row['baseline_group']}"
    return f"{row['group']} against the best fixed on {row['best_by']} ({row['baseline_group']})"


REACH_COLUMNS = ("env", "backend", "time_scale", "setting", "budget", "algo", "member", "baseline",
                 "baseline_setting", "threshold", "steps", "baseline_steps", "poi", "poi_low", "poi_high")


def reach_rows(rows: list[dict]) -> list[dict]:
    """One row per improvement row and threshold: each run's env steps to reach it ("never": not within the
    budget) and P(a member's run gets there sooner) with its interval (``improvements``' ``reach``)."""
    def runs(values) -> str:
        return " ".join("never" if np.isinf(v) else str(int(v)) for v in values)

    return [{**{k: r[k] for k in REACH_COLUMNS[:9]}, "threshold": threshold, "steps": runs(x),
             "baseline_steps": runs(y), "poi": poi, "poi_low": low, "poi_high": high}
            for r in rows for threshold, (x, y, poi, low, high) in r["reach"].items()]


def reach_table(rows: list[dict]) -> list[str]:
    head = ["env", "budget", "algo (member) over baseline", "return", "env steps to reach it, per run: algo",
            "baseline", "P(algo sooner) [95% CI]"]
    lines = [_cells(head), "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        lines.append(_cells([f"{r['env']} ({r['backend']}{_place_text(r)})", r["budget"],
                             f"{r['algo']} ({r['member']}) over {_baseline_text(r)}", f"{r['threshold']:g}",
                             r["steps"], r["baseline_steps"], _poi_text(r, "")]))
    return lines


def _place_text(row: dict) -> str:
    scale = f", k={row['time_scale']}" if row["time_scale"] > 1 else ""
    return scale + (f", {row['setting']}" if row["setting"] else "")


def _baseline_text(row: dict) -> str:
    return row["baseline"] + (", white" if row["member"] == "coloured" else "")


def _poi_text(row: dict, name: str) -> str:
    """P and its interval from ``<name>_poi``, ``<name>_poi_low``, ``<name>_poi_high`` (``poi``, ... for "")."""
    prefix = f"{name}_" if name else ""
    low, high = row[f"{prefix}poi_low"], row[f"{prefix}poi_high"]
    return f"{row[f'{prefix}poi']:.2f}" + ("" if low is None else f" [{low:.2f}, {high:.2f}]")


def provenance_table(stats: Sequence[GroupStats]) -> list[str]:
    """Where each group's numbers came from: seeds, code commits, CPUs and dates (summary.json of each run)."""
    head = ["env", "backend", "algo", "seeds", "code", "CPU", "finished (UTC)"]
    lines = [_cells(head), "|" + "|".join("---" for _ in head) + "|"]
    for s in stats:
        summaries = [run.summary or {} for run in s.runs]
        codes = sorted({x.get("code", "not recorded") for x in summaries}) if summaries else []
        cpus = sorted({x.get("cpu", "not recorded") for x in summaries})
        dates = sorted(x["finished"][:10] for x in summaries if "finished" in x)
        running = sum(1 for x in summaries if not x)
        when = (f"{dates[0]}" + (f" to {dates[-1]}" if dates[-1] != dates[0] else "")) if dates else ""
        if running:
            when += f"{'; ' if when else ''}{running} still running or stopped"
        lines.append(_cells([s.key.env, s.key.backend, s.label, " ".join(str(r.seed) for r in s.runs), ", ".join(codes),
                             "; ".join(cpus), when]))
    return lines


def _png_name(prefix: str, env: str, budget: int | None) -> str:
    return f"{prefix}_" + re.sub(r"[^A-Za-z0-9_.-]", "_", env) + (f"_{budget}" if budget else "") + ".png"


def write_budget_report(runs: Sequence[Run], budgets: Sequence[int], out_dir, *, page: Path | None = None,
                        source: str = "", interval: int | None = None, x: str = "steps",
                        budgets_given: Sequence[int] = (), thresholds: Sequence[float] = ()) -> dict[str, Path]:
    """Tables, improvement probabilities and curves at each budget, into ``out_dir`` (results.csv,
    improvements.csv, results.md, curves_<env>_<backend>_<budget>.png and, for runs at several k,
    time_scale_<env>_<backend>_<budget>.png), and, with ``page``, the same as a results page whose figures lie in
    the folder of its name beside it (``docs/results.md``: ``docs/results/``). At a budget only the runs that
    reached it count; a run extended past it counts with its curve up to it. Each of ``thresholds`` (returns)
    adds how soon each exploration member's runs and its baseline's first reached it (reach.csv and a table)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # A page's figures lie in the folder of its name beside it (docs/results.md: docs/results/), so that two pages'
    # figures of one env and budget do not overwrite each other.
    figures = out if page is None else Path(page).parent / Path(page).stem
    figures.mkdir(parents=True, exist_ok=True)
    rows, poi_rows, reached_rows, schedule_rows, sections, written = [], [], [], [], [], {}
    for budget in sorted(budgets):
        at = [run for run in runs if reached(run, budget)]
        waiting = [run for run in runs if not reached(run, budget) and (run.total_timesteps or 0) >= budget]
        header = [f"## At {budget:,} env steps", ""]
        if not at:
            sections += [*header, f"No run has reached {budget} steps yet ({len(waiting)} on their way).", ""]
            continue
        stats = [group_stats(key, group, interval, budget) for key, group in group_runs(at).items()]
        budget_rows = [{**table_row(s), "budget": budget} for s in stats]
        rows += budget_rows
        poi = improvements(stats, budget, thresholds)
        poi_rows += poi
        reach = reach_rows(poi)
        reached_rows += reach
        body = [*header, *results_table(budget_rows), ""]
        if waiting:
            body += [f"Not yet at {budget} steps (left out here): "
                     + ", ".join(f"{r.path.parent.name} ({r.backend}) seed {r.seed} (at {int(r.steps[-1])})"
                                 for r in waiting), ""]
        if poi:
            body += ["The exploration family, each member against its white baseline, place by place (env, "
                     "backend, k): the mean of each group and the probability of improvement, P (a run of the "
                     "first algorithm beats a run of the second):", "",
                     *improvement_table(poi), "",
                     "Welch's one-sided t-test beside it (secondary): the gap between the means, the p-values that "
                     "the member's mean is above its baseline's and below, and the smallest true gap the test at 5% "
                     "finds with 80% power given these runs' spreads (sample std, ddof 1):", "", *welch_table(poi),
                     ""]
        schedules = schedule_comparisons(stats, budget)
        schedule_rows += schedules
        if schedules:
            body += ["Schedules that choose themselves, place by place: every SusACER schedule against ACER, and "
                     "each schedule other than the fixed (linear) one against the best fixed schedule of its place, "
                     "the linear group with the highest mean, chosen on each measure on its own from the same runs "
                     "(which favours it); P is the probability that a run of the first beats a run of the second:",
                     "", *schedule_table(schedules), "", "Welch's one-sided t-test beside it (as above):", "",
                     *welch_table(schedules, _schedule_pair), ""]
        if reach:
            body += ["How soon each run first evaluated at a given return or above (within the budget; a run that "
                     "never did ranks after every run that did), and the probability that a run of the first "
                     "algorithm got there sooner than a run of the second:", "", *reach_table(reach), ""]
        scale_rows = time_scale_rows(stats)
        if scale_rows:
            body += ["Return against the control step's fineness k, at the same simulated time (a budget counts "
                     "steps of the env's own control step; at k the runs took k times as many env steps, each "
                     "earning 1/k of its reward, so returns compare across k):", "", *time_scale_table(scale_rows),
                     ""]
            # One figure per env and backend, as for the curves below: the same algo on two backends is two tasks.
            for env, backend in dict.fromkeys((r["env"], r["backend"]) for r in scale_rows):
                name = _png_name("time_scale", f"{env}_{backend}", budget)
                title = f"{env} ({backend}): final return against k, at {budget:,} steps of its own control step"
                chosen = [s for s in stats if (s.key.env, s.key.backend) == (env, backend)]
                written[name] = plot_time_scale(chosen, figures / name, title)
                link = name if page is None else f"{figures.name}/{name}"
                body += [f"![{env} ({backend}): return against k at {budget} steps]({link})", ""]
        paper = paper_table(budget_rows)
        if paper:
            body += ["The paper's numbers for the same settings, at the paper's budget (3e6 steps, not "
                     f"{budget}): reference only.", "", *paper, ""]
        # One figure per env and backend: Brax's hopper and PyBullet's are different tasks, and the paper's lines
        # belong beside the PyBullet runs only.
        for env, backend in dict.fromkeys((s.key.env, s.key.backend) for s in stats):
            name = _png_name("curves", f"{env}_{backend}", budget)
            title = f"{env} ({backend}): mean over runs, 95% bootstrap interval, to {budget:,} env steps"
            chosen = [s for s in stats if (s.key.env, s.key.backend) == (env, backend)]
            written[name] = plot_env(env, chosen, figures / name, title, x=x)
            link = name if page is None else f"{figures.name}/{name}"
            body += [f"![{env} ({backend}) at {budget} steps]({link})", ""]
        body += ["Where the numbers came from:", "", *provenance_table(stats), ""]
        sections += body
    columns = ("budget", *TABLE_COLUMNS)
    written["results.csv"] = write_atomic(out / "results.csv", csv_text(columns, rows))
    written["improvements.csv"] = write_atomic(out / "improvements.csv", csv_text(IMPROVEMENT_COLUMNS, poi_rows))
    if schedule_rows:
        written["schedules.csv"] = write_atomic(out / "schedules.csv", csv_text(SCHEDULE_COLUMNS, schedule_rows))
    if thresholds:
        written["reach.csv"] = write_atomic(out / "reach.csv", csv_text(REACH_COLUMNS, reached_rows))
    command = (f"python -m susacer_jax.report {source}" + "".join(f" --budget {b}" for b in budgets_given)
               + "".join(f" --threshold {t:g}" for t in thresholds)
               + (f" --x {x}" if x != "steps" else "") + (f" --page {page}" if page else ""))
    title = kept_title(Path(page)) if page is not None else DEFAULT_TITLE
    intro = [title, "", f"Written by `{command}` from the run folders under `{source}`; do not edit it by "
             "hand, except its title and a reading between the reading markers, which the report keeps.", "",
             STATISTICS_NOTE,
             "Each table counts only the runs that reached its budget; a run "
             "extended past a budget counts there with its first evaluations, which are those of the shorter run.",
             ""]
    reading = kept_reading(Path(page)) if page is not None else []
    text = "\n".join([*intro, *reading, *sections]).rstrip("\n") + "\n"
    written["results.md"] = write_atomic(out / "results.md", text)
    if page is not None:
        written[str(page)] = write_atomic(Path(page), text)
    return written


READING_START, READING_END = "<!-- reading: written by hand, kept by the report -->", "<!-- /reading -->"
DEFAULT_TITLE = "# Results"


def kept_title(page: Path) -> str:
    """An existing page's title line (its first line, a level-1 heading), kept when the page is written again so
    that a page of its own (a verdict, a campaign) can be named by hand; ``DEFAULT_TITLE`` for a new page."""
    if not page.is_file():
        return DEFAULT_TITLE
    first = page.read_text().split("\n", 1)[0]
    return first if first.startswith("# ") else DEFAULT_TITLE


def kept_reading(page: Path) -> list[str]:
    """The hand-written reading of an existing results page: the lines from READING_START to READING_END, kept
    verbatim (markers included) when the page is written again, so the tables regenerate beneath their prose.
    Empty if the page or the block does not exist; a block opened and not closed is an error, not dropped."""
    if not page.is_file():
        return []
    lines = page.read_text().splitlines()
    if READING_START not in lines:
        return []
    start = lines.index(READING_START)
    if READING_END not in lines[start:]:
        raise ReportError(f"{page}: '{READING_START}' has no closing '{READING_END}'")
    end = start + lines[start:].index(READING_END)
    return [*lines[start:end + 1], ""]


# --- time scales (env.time_scale): the same task at k times finer control


def time_scale_table(rows: list[dict]) -> list[str]:
    head = ["env", "backend", "algo", "k", "seeds", "final, mean ± std", "final, IQM [95% CI]", "AULC, mean ± std",
            "AULC, IQM [95% CI]"]
    lines = [_cells(head), "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        setting = r["algo"] + (f" E0={r['e0']} T_E={r['te']}" if r["e0"] is not None else "")
        lines.append(_cells([r["env"], r["backend"], setting, r["time_scale"], r["seeds"],
                             _pm(r["final_mean"], r["final_std"]),
                             _interval_text(r["final_iqm"], r["final_iqm_low"], r["final_iqm_high"]),
                             _pm(r["aulc_mean"], r["aulc_std"]),
                             _interval_text(r["aulc_iqm"], r["aulc_iqm_low"], r["aulc_iqm_high"])]))
    return lines


def runs_per_k(members: Sequence[GroupStats]) -> str:
    """The legend's count of runs: "n=3 per k" where every k has as many, else each k's count ("n=3 at k=1, 1 at
    k=10"), so that a k with fewer seeds is not read as having the others' count."""
    counts = [len(m.runs) for m in members]
    if len(set(counts)) == 1:
        return f"n={counts[0]} per k"
    return "n=" + ", ".join(f"{n} at k={m.key.time_scale}" for n, m in zip(counts, members, strict=True))


def plot_time_scale(stats: Sequence[GroupStats], path: Path, title: str) -> Path:
    """Final return against k (log axis), one line per setting that ran at two or more k (the table's settings):
    the mean over runs with the bootstrap 95% interval of the mean as error bars."""
    fig = figure(8, 4.5)
    ax = fig.add_subplot()
    settings = [members for members in by_setting(stats) if len(members) > 1]
    ticks = sorted({m.key.time_scale for members in settings for m in members})
    for members in settings:
        ks = np.array([m.key.time_scale for m in members])
        means = np.array([m.finals.mean() for m in members])
        bands = [seed_statistics.mean_interval_band(m.finals[:, None]) for m in members]
        low = np.array([b[0][0] for b in bands])
        high = np.array([b[1][0] for b in bands])
        label = f"{members[0].label.rsplit(' k=', 1)[0]} ({runs_per_k(members)})"
        ax.errorbar(ks, means, yerr=[np.maximum(means - low, 0), np.maximum(high - means, 0)], marker="o",
                    capsize=4, label=label)
    ax.set_xscale("log")
    ax.minorticks_off()  # only the k that ran are labelled
    ax.set_xticks(ticks)
    ax.set_xticklabels([str(k) for k in ticks])
    ax.set_xlabel("k: control k times finer than the env's own step")
    ax.set_ylabel("final evaluation return (env's units)")
    finish_axes(ax, title)
    return write_png(fig, path)


# --- ablation (E0 x T_E)


def _grid_axes(rows: Sequence[dict]) -> tuple[list, list]:
    e0s = sorted({r["e0"] for r in rows}, key=float)
    tes = sorted({r["te"] for r in rows}, key=float)
    return e0s, tes


def _panels(rows: Sequence[dict]) -> dict[tuple[str, str, str], list[dict]]:
    """Rows by (env, backend, algo): one E0 × T_E grid each."""
    panels: dict[tuple[str, str, str], list[dict]] = {}
    for r in rows:
        panels.setdefault((r["env"], r["backend"], r["algo"]), []).append(r)
    return panels


def _ablation_markdown(rows: list[dict], interval: int | None) -> str:
    grid = f"each run subsampled to every {interval} steps" if interval else "each run's own evaluations"
    lines = [
        "# Ablation: E0 × T_E",
        "",
        "Final result = last evaluation return; AULC = average evaluation return over training (trapezoid).",
        "Mean ± std over seeds (population std, ddof = 0, as the paper's code); runs per cell in the CSV.",
        "In brackets: the paper's ablation (PyBullet, 3e6 env steps, evaluation every 3e4 steps).",
        f"Grid: {grid}; a cell's runs are compared on the steps they all reached.",
    ]
    for (env, backend, algo), panel in _panels(rows).items():
        e0s, tes = _grid_axes(panel)
        cells = {(r["e0"], r["te"]): r for r in panel}
        steps = sorted({r["steps"] for r in panel})
        for title, metric in (("final result", "final"), ("AULC", "aulc")):
            lines += ["", f"## {env} ({backend}, {algo}): {title} at {'/'.join(map(str, steps))} steps", ""]
            lines.append("| E0 \\ T_E | " + " | ".join(str(te) for te in tes) + " |")
            lines.append("|---|" + "|".join("---" for _ in tes) + "|")
            for e0 in e0s:
                out = []
                for te in tes:
                    r = cells.get((e0, te))
                    if r is None:
                        out.append("")
                        continue
                    ours = _pm(r[f"{metric}_mean"], r[f"{metric}_std"])
                    paper = _pm(r[f"paper_{metric}_mean"], r[f"paper_{metric}_std"])
                    out.append(ours + (f" ({paper})" if paper else ""))
                lines.append(f"| {e0} | " + " | ".join(out) + " |")
        notes = [f"E0={r['e0']}, T_E={r['te']}: {r['note']}" for r in panel if r["note"]]
        if notes:
            lines += ["", "Notes:", *(f"- {n}" for n in notes)]
    return "\n".join(lines) + "\n"


def plot_ablation(env: str, rows: Sequence[dict], path: Path) -> Path:
    """Heat map(s) of the final result over E0 (rows) × T_E (columns), one panel per (backend, algo) of ``env``;
    each cell annotated with mean ± std over seeds and the paper's mean."""
    panels = _panels(rows)
    fig = figure(6.5 * len(panels), 5)
    for number, ((_, backend, algo), panel) in enumerate(panels.items()):
        ax = fig.add_subplot(1, len(panels), number + 1)
        e0s, tes = _grid_axes(panel)
        cells = {(r["e0"], r["te"]): r for r in panel}
        values = np.full((len(e0s), len(tes)), np.nan)
        for (e0, te), r in cells.items():
            values[e0s.index(e0), tes.index(te)] = r["final_mean"]
        image = ax.imshow(np.ma.masked_invalid(values), cmap="viridis", aspect="auto", origin="upper")
        fig.colorbar(image, ax=ax, label="final result (mean over seeds)")
        finite = values[np.isfinite(values)]
        middle = (finite.min() + finite.max()) / 2 if finite.size else 0.0
        for (e0, te), r in cells.items():
            i, j = e0s.index(e0), tes.index(te)
            text = f"{_pm(r['final_mean'], r['final_std'])}\nn={r['runs']}"
            if r["paper_final_mean"] is not None:
                text += f"\npaper {_pm(r['paper_final_mean'], r['paper_final_std'])}"
            color = "black" if values[i, j] > middle else "white"
            ax.text(j, i, text, ha="center", va="center", fontsize=8, color=color)
        ax.set_xticks(range(len(tes)), [f"{te:g}" for te in tes])
        ax.set_yticks(range(len(e0s)), [f"{e0:g}" for e0 in e0s])
        ax.set_xlabel("T_E (environment steps)")
        ax.set_ylabel("E_0")
        ax.set_title(f"{env} ({backend}, {algo}): final result at {max(r['steps'] for r in panel)} steps")
    return write_png(fig, path)


def write_ablation(runs: Sequence[Run], out_dir, interval: int | None = None, warn=None) -> dict[str, Path]:
    """Write ablation.csv, ablation.md and ablation_<env>.png into ``out_dir``; returns {file name: path}."""
    kept = [r for r in runs if r.e0 is not None and r.te is not None]
    left_out = sorted({r.algo for r in runs} - {r.algo for r in kept})
    if left_out and warn is not None:
        warn(f"ablation: leaving out runs of {', '.join(left_out)} (no E0/T_E schedule)")
    if not kept:
        raise ReportError("no SusACER runs (with algo.e0 and algo.te) to lay out on an E0 × T_E grid")
    for run in kept:
        if not isinstance(run.e0, int | float) or not isinstance(run.te, int | float):
            raise ReportError(f"{run.path}: algo.e0 / algo.te are not numbers ({run.e0!r}, {run.te!r})")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stats = [group_stats(key, group, interval) for key, group in group_runs(kept).items()]
    rows = ablation_table(stats)
    written = {
        "ablation.csv": write_atomic(out / "ablation.csv", csv_text(ABLATION_COLUMNS, rows)),
        "ablation.md": write_atomic(out / "ablation.md", _ablation_markdown(rows, interval)),
    }
    for env in dict.fromkeys(r["env"] for r in rows):
        name = _png_name("ablation", env, None)
        written[name] = plot_ablation(env, [r for r in rows if r["env"] == env], out / name)
    return written


# --- command line


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m susacer_jax.report", description=__doc__.split("\n\n")[2].replace("\n", " ")
    )
    parser.add_argument("paths", nargs="+", metavar="RUN_DIR", help="run folders or folders above them")
    parser.add_argument("--out", default="report", metavar="DIR", help="output folder (default: ./report)")
    parser.add_argument(
        "--interval",
        metavar="N",
        type=int,
        default=None,
        help="subsample each run to this evaluation grid first (the paper: 30000)",
    )
    parser.add_argument(
        "--budget", metavar="N", type=int, action="append", default=None,
        help="a table per budget (env steps), counting the runs that reached it; repeatable (default: a campaign "
             "root's grid budgets, else one table of every run)",
    )
    parser.add_argument("--x", choices=X_AXES, default="steps",
                        help="the curves' x axis: steps of the env's own control step (default), simulated "
                             "seconds (from evaluations.csv's seconds column), a sustain schedule's clock (env steps "
                             "per environment: per_env; gradient steps: updates), or wall-clock seconds (wall, "
                             "from metrics.csv)")
    parser.add_argument("--y", metavar="COLUMN", default=RETURN,
                        help="draw the curves of this evaluations.csv column instead (an env_<name> column: "
                             "env_x_velocity on Brax, env_progress on PyBullet, ...); writes <COLUMN>_<env>.png only")
    parser.add_argument("--threshold", metavar="RETURN", type=float, action="append", default=[],
                        help="with a table per budget: how soon each exploration member's runs and its baseline's "
                             "first reached this evaluation return, and P(sooner); repeatable")
    parser.add_argument("--page", metavar="FILE", default=None,
                        help="also write the report as a results page (docs/results.md), its figures in the folder "
                             "of its name beside it (docs/results/)")
    parser.add_argument(
        "--ablation",
        action="store_true",
        help="lay SusACER runs out on an E0 x T_E grid per env beside the paper's ablation (ablation.{csv,md,png})",
    )
    parser.add_argument("--tensorboard", action="store_true",
                        help="write each run folder's TensorBoard events from its CSV files (where it has none: "
                             "results/ keeps the CSV files only), then stop")
    args = parser.parse_args(argv)
    if args.tensorboard:
        from susacer_jax.run.logger import events_from_files

        written = [p for p in map(events_from_files, find_runs(args.paths)) if p is not None]
        print(f"wrote TensorBoard events for {len(written)} run folders (tensorboard --logdir {' '.join(args.paths)})")
        return 0
    try:
        if args.interval is not None and args.interval <= 0:
            raise ReportError(f"--interval must be > 0, got {args.interval}")
        runs = []
        for folder in find_runs(args.paths):
            try:
                runs.append(load_run(folder))
            except NoEvaluationsError as error:
                print(f"report: warning: skipping {error}", file=sys.stderr)
        if not runs:
            raise ReportError(f"no run folders with evaluations found under: {' '.join(args.paths)}")
        budgets = args.budget
        if budgets is None and len(args.paths) == 1:
            budgets = campaign_budgets(Path(args.paths[0]))
        if budgets is not None and any(b <= 0 for b in budgets):
            raise ReportError(f"--budget must be > 0, got {min(budgets)}")
        if args.threshold and (args.ablation or args.y != RETURN or (budgets is None and args.page is None)):
            raise ReportError("--threshold belongs to the tables per budget: give it with --budget or --page")
        if args.y != RETURN:
            if args.ablation or args.page is not None or (args.budget and len(args.budget) > 1):
                raise ReportError("--y draws one column's curves: give it alone, or with one --budget")
            written = write_curves(runs, args.y, args.out, args.interval, x=args.x,
                                   budget=args.budget[0] if args.budget else None)
            print(f"{len(runs)} runs; wrote " + ", ".join(str(p) for p in written.values()))
            return 0
        if args.ablation:
            warn = functools.partial(print, "report: warning:", file=sys.stderr)
            written = write_ablation(runs, args.out, args.interval, warn=warn)
        elif budgets is not None or args.page is not None:
            budgets = budgets or [max(int(run.steps[-1]) for run in runs)]
            written = write_budget_report(runs, budgets, args.out, page=args.page and Path(args.page),
                                          source=" ".join(args.paths), interval=args.interval, x=args.x,
                                          budgets_given=args.budget or (), thresholds=args.threshold)
        else:
            written = write_report(runs, args.out, args.interval, x=args.x)
    except ReportError as error:
        print(f"report: error: {error}", file=sys.stderr)
        return 2
    print(written["ablation.md" if args.ablation else "results.md"].read_text(), end="")
    print(f"{len(runs)} runs; wrote " + ", ".join(str(p) for p in written.values()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
