"""Golden runs: tiny fixed-seed runs of every algorithm on a Brax and a PyBullet env, against the files they wrote
when they were stored (tests/golden/<profile>/<case>/). A change that alters any number of a run fails here, so a
refactor keeps every stored result valid (results/ holds runs of the same code paths at full size).

A change that must alter numbers stores new golden files in its own commit, saying why and which stored results
it invalidates: ``SUSACER_WRITE_GOLDEN=1 python -m pytest tests/test_golden.py`` rewrites them.

The files are kept per CPU profile, ``tests/golden/<profile>/<case>/``: the vector extensions the CPU has
(``provenance.cpu_extensions``: ``avx2``, ``avx2_avx512f``, ...). XLA's CPU runtime picks its kernels by them, so one
program rounds differently in its last digits on an AVX2 and an AVX-512 machine (relative differences of 1e-7 to
3e-5 in the losses, which a tiny run carries into its evaluations). On a CPU of a profile with no files yet, write
them from a clean checkout of the last commit whose goldens passed on another profile (``git worktree add``), never
from a working tree with changes: so they are the same program's numbers. A case added later, whose files exist on
other profiles only, is skipped on this one until they are written here: its numbers on this CPU are not known.
"""

import csv
import os
import shutil
from pathlib import Path

import pytest
from conftest import TINY, compose_config

from susacer_jax.run.loop import train
from susacer_jax.run.provenance import cpu_extensions

GOLDEN_ROOT = Path(__file__).resolve().parent / "golden"
PROFILE = "_".join(cpu_extensions()) or "baseline"
GOLDEN = GOLDEN_ROOT / PROFILE
WRITE = os.environ.get("SUSACER_WRITE_GOLDEN") == "1"
TIMING = {"wall_s", "train_s"}  # wall-clock columns of metrics.csv: never the same twice

def _without_algo(overrides: list[str]) -> list[str]:
    return [o for o in overrides if not o.startswith("algo.")]  # TINY's algo.* fields are the off-policy ones


OFF_POLICY = {
    "susacer": ["algo=susacer", "algo.e0=3", "algo.te=1000"],
    "acer": ["algo=acer"],
    "sussac": ["algo=sussac", "algo.e0=3", "algo.te=1000"],
    "sac": ["algo=sac"],
}
# The stored files were written at a constant step size with no KL stop (PPO's defaults then); kept so.
PPO = ["algo=ppo", "algo.horizon=8", "algo.minibatch_size=8", "algo.epochs=2", "algo.hidden_sizes=[16,16]",
       "algo.lr_schedule=constant", "algo.target_kl=null"]
BRAX = [*TINY]  # inverted_pendulum on Brax's generalized pipeline, 4 envs, 1200 steps
# Hopper without its tuned settings (susacer_jax/configs/tuned/): the golden runs test the code paths, at the
# configs/algo/ files alone.
PYBULLET = [*TINY, "env=hopper", "~tuned@algo", "env.backend=pybullet", "num_envs=2", "env.episode_length=60",
            "eval.episodes=1", "total_timesteps=800"]

CASES = {
    **{f"brax-{algo}": [*BRAX, *overrides] for algo, overrides in OFF_POLICY.items()},
    "brax-ppo": [*_without_algo(BRAX), *PPO, "total_timesteps=256", "eval.interval=64"],
    **{f"pybullet-{algo}": [*PYBULLET, *overrides] for algo, overrides in OFF_POLICY.items()},
    "pybullet-ppo": [*_without_algo(PYBULLET), *PPO, "total_timesteps=256", "eval.interval=64"],
    "brax-acerac": [*BRAX, "algo=acerac"],
    "pybullet-acerac": [*PYBULLET, "algo=acerac"],
}


def _rows(path: Path) -> list[dict]:
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("case", list(CASES))
def test_a_tiny_run_writes_its_golden_files(case, tmp_path):
    golden = GOLDEN / case
    if not WRITE and GOLDEN.is_dir() and not golden.is_dir():
        # A case added since this profile's files were written: its numbers on this CPU are not known yet.
        elsewhere = sorted(p.name for p in GOLDEN_ROOT.iterdir() if (p / case).is_dir())
        pytest.skip(f"{case}: golden files stored for {', '.join(elsewhere) or 'no profile'} only; write this "
                    f"profile's ({PROFILE}) from a clean checkout (this module's docstring)")
    run_dir = tmp_path / case
    train(compose_config(*CASES[case], "checkpoint.every=0"), run_dir, log=lambda *_: None)
    if WRITE:
        golden.mkdir(parents=True, exist_ok=True)
        shutil.copy(run_dir / "evaluations.csv", golden / "evaluations.csv")
        rows = [{k: v for k, v in row.items() if k not in TIMING} for row in _rows(run_dir / "metrics.csv")]
        with open(golden / "metrics.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        pytest.skip(f"wrote {golden}")
    if not golden.is_dir():
        known = ", ".join(sorted(p.name for p in GOLDEN_ROOT.iterdir() if p.is_dir()))
        pytest.fail(f"no golden files for this CPU's profile {PROFILE!r} (stored: {known}); write them from a clean "
                    "checkout of the last commit whose goldens passed (this module's docstring)")
    # Every stored column is still written with the same values, to the digit (new columns may stand beside them).
    for name in ("evaluations.csv", "metrics.csv"):
        ours, stored = _rows(run_dir / name), _rows(golden / name)
        assert len(ours) == len(stored), name
        for row, stored_row in zip(ours, stored, strict=True):
            assert {k: row.get(k) for k in stored_row} == stored_row, name
