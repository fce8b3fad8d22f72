"""Shared pieces of the end-to-end training benchmarks (bench_train.py, bench_sac.py, bench_ppo.py): one run of our
trainer and one run of Brax's own SAC or PPO trainer, each reporting environment steps/s while learning and the
return it reached, and the per-env summary of several seeds.

The two trainers of a seed take turns (:func:`take_turns`, since session 16): each runs in its own thread until its
next progress report (after each evaluation), then waits while the other runs to its next one, so that our chunk k
and Brax's epoch k run one after the other, on the same stretch of this shared machine, and never at once. Before,
one whole run followed the other, and minutes-long swings of the machine's speed fell on one side only.

Throughput excludes compilation and evaluation: for us the chunks after the first (metrics.csv; for the off-policy
algorithms the first holds the warm-up without updates), for Brax its epochs after the first (its own
``training/sps`` per epoch; the first holds its compilation). Before session 3's last change Brax's figure was
its last epoch alone, which favoured Brax whenever it sped up during a run.
"""

import argparse
import csv
import functools
import os
import sys
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path

import jax
import numpy as np
from hydra import compose, initialize_config_dir

from envs import sharding
from susacer_jax.train import train

CONFIG_DIR = str(Path(__file__).resolve().parents[1] / "configs")


def ours(overrides: list[str], report: Callable[[], None] = lambda: None) -> dict:
    """Train with these config overrides (``logger.progress=false`` added); env steps/s over the chunks after the
    first (which holds the warm-up without updates), compile time and the final evaluation's return. ``report()``
    is called after every evaluation (outside the timed part of the loop)."""
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("config", overrides=[*overrides, "logger.progress=false"])
    with tempfile.TemporaryDirectory() as run_dir:
        summary = train(cfg, run_dir, log=lambda *_: None, progress_fn=lambda step, row: report())
        with open(Path(run_dir) / "metrics.csv") as f:
            rows = list(csv.DictReader(f))
        with open(Path(run_dir) / "evaluations.csv") as f:
            curve = [(int(r["step"]), float(r["return_mean"])) for r in csv.DictReader(f)]
    # rows[0] is the end of the first chunk: the rate runs from there to the end. (Before session 6 this started at
    # rows[1], leaving out the first two chunks while Brax's side leaves out one epoch.)
    first, last = rows[0], rows[-1]
    span = float(last["train_s"]) - (float(first["train_s"]) if len(rows) > 1 else 0.0)
    steps = int(last["step"]) - (int(first["step"]) if len(rows) > 1 else 0)
    marks = [(0, 0.0)] + [(int(r["step"]), float(r["train_s"])) for r in rows]
    by_interval = [(s1, (s1 - s0) / (t1 - t0)) for (s0, t0), (s1, t1) in zip(marks, marks[1:], strict=False)]
    return {"env_steps_per_s": steps / span, "compile_s": summary["compile_s"],
            "final_return": summary["final_return"], "curve": curve, "steps_per_s_by_interval": by_interval}


def brax_sac(env_name: str, backend: str, steps: int, report: Callable[[], None] = lambda: None,
             **settings) -> dict:
    """Brax's ``agents.sac.train`` on ``brax.envs.get_environment(env_name, backend)`` for ``steps`` environment
    steps; ``settings`` go to ``sac.train`` (episode_length 1000 and one progress report per evaluation added).
    ``report()`` is called at each of Brax's progress reports (outside its timed epochs)."""
    from brax.training.agents.sac import train as sac

    return _brax_run(sac.train, env_name, backend, steps, report, **settings)


def brax_ppo(env_name: str, backend: str, steps: int, report: Callable[[], None] = lambda: None,
             **settings) -> dict:
    """Brax's ``agents.ppo.train``, as :func:`brax_sac`."""
    from brax.training.agents.ppo import train as ppo

    return _brax_run(ppo.train, env_name, backend, steps, report, **settings)


def _brax_run(brax_train, env_name: str, backend: str, steps: int, report: Callable[[], None], **settings) -> dict:
    from brax import envs as brax_envs

    current = getattr(jax, "device_put_replicated", None)
    if current is None or getattr(current, "stand_in", False):
        # brax 0.14.2 calls this name, which jax 0.10 removed: the same placement, a leading axis of one copy per
        # device, placed as jax.pmap places its outputs (a mesh whose one axis is named after this trainer's pmap
        # axis; set again for every run, as the trainer may differ). Until session 16 the mesh's axis had another
        # name, so Brax's first call of its training epoch took these arrays with another sharding than its later
        # calls, and its second epoch compiled the epoch again (about 2.5 s of a 4 s epoch on hopper): every
        # stored figure of Brax's second interval holds it.
        axis_name = sys.modules[brax_train.__module__]._PMAP_AXIS_NAME

        def device_put_replicated(x, devices):
            stacked = jax.tree.map(lambda y: np.stack([np.asarray(y)] * len(devices)), x)
            return jax.pmap(lambda tree: tree, axis_name=axis_name, devices=devices)(stacked)

        device_put_replicated.stand_in = True
        jax.device_put_replicated = device_put_replicated
    progress = []

    def progress_fn(step, metrics):
        progress.append((step, metrics))
        report()

    brax_train(
        environment=brax_envs.get_environment(env_name, backend=backend), num_timesteps=steps,
        episode_length=1000, progress_fn=progress_fn, **settings,
    )
    last = progress[-1][1]
    sps = [float(m["training/sps"]) for _, m in progress if "training/sps" in m]
    # Like ours: the rate over the epochs after the first (which holds Brax's compilation). Every epoch has the
    # same number of steps, so the rate over them is the harmonic mean of their rates.
    later = sps[1:] or sps
    return {"env_steps_per_s": len(later) / sum(1 / rate for rate in later),
            "final_return": float(last["eval/episode_reward"]),
            "curve": [(int(step), float(m["eval/episode_reward"])) for step, m in progress],
            # Brax's first epoch includes its compilation; its later epochs are comparable with our chunks.
            "steps_per_s_by_interval": [(int(step), float(m["training/sps"])) for step, m in progress
                                        if "training/sps" in m]}


def summarize(runs: dict[str, list[dict]]) -> dict:
    """Per side ("ours", "brax": one result per seed): mean env steps/s, final return mean/std, the curves; plus
    the steps/s ratio ours / Brax and the difference of the mean final returns.

    Also the seed-mean steps/s of every evaluation interval and their ratio ours / Brax interval by interval, which
    show how each side's rate moves during a run (Brax's first interval holds its compilation; its second held a
    second compilation until session 16, see _brax_run), and ``steps_per_s_ratio_median_of_pairs``: the median,
    over every seed's intervals 2 to N, of ours / Brax in the same interval. The two runs of a seed take turns
    (take_turns), so the two figures of a pair were measured one right after the other: this ratio is the least
    disturbed by the machine's swings, which move a whole interval's rate by up to a third here.

    Session 3's CPU once gave halfcheetah 0.93 s per 32 x 64 steps with zero actions against 1.20 s with clipped
    normal ones; on the AVX-512 CPU of sessions 5-8 neither the action scale (0 to 3) nor a trained policy (Brax's
    own, frozen at 3e5 steps) changed the cost of a step."""
    row = {}
    for side, side_runs in runs.items():
        finals = [r["final_return"] for r in side_runs]
        row[side] = {"env_steps_per_s": float(np.mean([r["env_steps_per_s"] for r in side_runs])),
                     "final_return_mean": float(np.mean(finals)), "final_return_std": float(np.std(finals)),
                     "final_returns": finals, "curves": [r["curve"] for r in side_runs],
                     "steps_per_s_by_interval": np.mean(
                         [[rate for _, rate in r["steps_per_s_by_interval"]] for r in side_runs], axis=0).tolist()}
    row["ours"]["compile_s"] = [r["compile_s"] for r in runs["ours"]]
    row["steps_per_s_ratio"] = row["ours"]["env_steps_per_s"] / row["brax"]["env_steps_per_s"]
    pairs = zip(row["ours"]["steps_per_s_by_interval"], row["brax"]["steps_per_s_by_interval"], strict=True)
    row["steps_per_s_ratio_by_interval"] = [ours / brax for ours, brax in pairs]
    pair_ratios = []
    for ours_run, brax_run in zip(runs["ours"], runs["brax"], strict=True):
        rates = zip(ours_run["steps_per_s_by_interval"], brax_run["steps_per_s_by_interval"], strict=True)
        pair_ratios += [ours_rate / brax_rate for (_, ours_rate), (_, brax_rate) in list(rates)[1:]]
    row["steps_per_s_ratio_pairs"] = pair_ratios  # seed by seed, intervals 2 to N
    row["steps_per_s_ratio_median_of_pairs"] = float(np.median(pair_ratios)) if pair_ratios else float("nan")
    row["return_difference"] = row["ours"]["final_return_mean"] - row["brax"]["final_return_mean"]
    return row


def comparison_parser(description: str, default_steps: int) -> argparse.ArgumentParser:
    """The options every ours-vs-Brax benchmark takes: --steps, --envs, --seeds, --backend, --host-devices."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--steps", type=int, default=default_steps)
    parser.add_argument("--envs", nargs="+", default=["hopper", "halfcheetah"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--backend", default="generalized")
    parser.add_argument("--host-devices", type=int, default=1,
                        help="CPU devices of this process, for both sides: ours splits its physics over them "
                             "(envs/sharding.py), Brax's trainers pmap over them")
    return parser


def use_host_devices(count: int) -> int:
    """Give this process ``count`` CPU devices (before JAX starts) and return how many it has."""
    if count < 1:
        raise SystemExit(f"error: --host-devices={count} must be an integer >= 1")
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {sharding.HOST_DEVICE_FLAG}={count}"
    if len(jax.devices()) != count:
        raise RuntimeError(f"--host-devices={count}, but JAX started with {len(jax.devices())} devices")
    return count


class Turns:
    """Whose turn it is, between two sides running in two threads: a side computes only in its turn, and hands the
    turn over at its progress reports. A side that has finished no longer takes turns: the other runs on alone."""

    def __init__(self, first: str, second: str):
        self._changed = threading.Condition()
        self._turn = first
        self._other = {first: second, second: first}
        self._running = {first, second}

    def wait(self, side: str) -> None:
        """Block until it is ``side``'s turn."""
        with self._changed:
            self._changed.wait_for(lambda: self._turn == side)

    def hand_over(self, side: str) -> None:
        """``side`` is at a progress report: the other side (if it is still running) runs to its next report or its
        end, then ``side`` goes on."""
        with self._changed:
            if self._other[side] in self._running:
                self._turn = self._other[side]
                self._changed.notify_all()
                self._changed.wait_for(lambda: self._turn == side)

    def finish(self, side: str) -> None:
        """``side`` has finished (or failed): the turn passes to the other side for good."""
        with self._changed:
            self._running.discard(side)
            self._turn = self._other[side]
            self._changed.notify_all()


def take_turns(runs: dict[str, Callable[[Callable[[], None]], dict]]) -> dict[str, dict]:
    """Two runs, ``runs[side](report)`` for the two sides in the dict's order, each in its own thread and each
    calling ``report()`` at its progress reports, computing by turns: the first side runs to its first report
    (compilation, the evaluation at step 0), then the second to its first, then the first to its second, and so on.
    Only one side computes at any time, and a side's timed chunks or epochs hold none of the other's work (both
    trainers time only their own training calls, never their progress callbacks). Returns {side: result}; an
    exception in either side is raised here after both threads have ended."""
    first, second = runs
    turns = Turns(first, second)
    results, errors = {}, []

    def run(side):
        try:
            turns.wait(side)
            results[side] = runs[side](lambda: turns.hand_over(side))
        except BaseException as error:  # noqa: BLE001 -- raised again in the calling thread below
            errors.append(error)
        finally:
            turns.finish(side)

    threads = [threading.Thread(target=run, args=(side,), name=f"bench-{side}") for side in runs]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    if errors:
        raise errors[0]
    return results


def compare(env_names: list[str], seeds: list[int], run_ours, run_brax) -> dict:
    """Per env, every seed on both sides (``run_ours(env_name, seed, report)`` / ``run_brax(env_name, seed,
    report)``), the two runs of a seed taking turns interval by interval (:func:`take_turns`), then
    :func:`summarize`: {env_name: row}, each row with the side that started first per seed ("first").

    The side that starts first alternates from seed to seed (ours first for the 1st, 3rd, ... seed). Until session 7
    ours always ran first; on this shared machine the rate of a run depends on when it runs, so a fixed order can
    favour one side. Session 7, PPO hopper, seed 0, one CPU: ours / Brax 0.92 with ours first, 0.965 with Brax first.
    Until session 15 the two runs of a seed ran one after the other, not by turns.
    """
    runners = {"ours": run_ours, "brax": run_brax}
    result = {}
    for env_name in env_names:
        runs = {"ours": [], "brax": []}
        first = []
        for index, seed in enumerate(seeds):
            order = ("ours", "brax") if index % 2 == 0 else ("brax", "ours")
            pair = take_turns({side: functools.partial(runners[side], env_name, seed) for side in order})
            for side in order:
                runs[side].append(pair[side])
            first.append(order[0])
        result[env_name] = summarize(runs) | {"first": first}
    return result
