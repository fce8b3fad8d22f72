"""A 9-point sweep (E_0 x T_E, 3 x 3) as one vectorised job against the same 9 runs one after another.

    PYTHONPATH=. python benchmarks/sweep.py [--env hopper] [--total-timesteps 50000] [--out DIR]
                                            [-- EXTRA_OVERRIDES...]

Both sides are measured end to end as a user runs them, from the shell: the vectorised side is one process,
``python -m susacer_jax.train -m env=hopper algo.e0=2,4,8 algo.te=3e4,1e5,3e5 hydra/launcher=vectorized``; the
sequential side is 9 processes ``python -m susacer_jax.train env=hopper algo.e0=.. algo.te=..`` run one after
another. Everything else is the embedded default (config.yaml, algo/susacer.yaml of susacer_jax/configs: num_envs 64,
4 updates of batch 256 per vector step, 256-256 networks, evaluation every 3e4 steps). Each side gets its own
empty JAX compilation cache, so the sequential runs 2..9 load run 1's compiled program from disk (as they would
for a user) and the vectorised job compiles once.

Prints one JSON line: total wall time of each side, their ratio (target <= 0.4), compile and training seconds
(from the runs' summary.json), and whether each point's evaluations.csv is identical on both sides.
Progress goes to stderr.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from measure import log, provenance

REPO = Path(__file__).resolve().parents[1]
E0S = ("2", "4", "8")
TES = ("3e4", "1e5", "3e5")
TARGET_RATIO = 0.4


def run(args: list[str], cache: Path, log_path: Path) -> float:
    env = {**os.environ, "SUSACER_JAX_CACHE": str(cache)}
    start = time.perf_counter()
    with open(log_path, "w") as out:
        done = subprocess.run([sys.executable, "-m", "susacer_jax.train", *args], cwd=REPO, env=env,
                              stdout=out, stderr=subprocess.STDOUT)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"sweep benchmark: {' '.join(args)} failed ({done.returncode}); see {log_path}")
    return wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="hopper")
    parser.add_argument("--total-timesteps", type=int, default=50_000)
    parser.add_argument("--out", default=None, help="keep the run folders here (default: a temporary folder)")
    parser.add_argument("extra", nargs="*", help="more overrides for both sides (e.g. num_envs=32)")
    args = parser.parse_args()
    root = Path(args.out or tempfile.mkdtemp(prefix="sweep_benchmark_"))
    root.mkdir(parents=True, exist_ok=True)
    common = [f"env={args.env}", f"total_timesteps={args.total_timesteps}", "logger.progress=false", *args.extra]
    points = [(e0, te) for e0 in E0S for te in TES]  # Hydra's order for algo.e0=...,algo.te=...

    log(f"vectorised: {len(points)} points in one job -> {root / 'vectorized'}")
    vector_wall = run(
        ["-m", *common, f"algo.e0={','.join(E0S)}", f"algo.te={','.join(TES)}", "hydra/launcher=vectorized",
         f"hydra.sweep.dir={root / 'vectorized'}"],
        root / "cache_vectorized", root / "vectorized.log",
    )
    log(f"vectorised: {vector_wall:.1f} s")

    sequential_walls = []
    for index, (e0, te) in enumerate(points):
        wall = run([*common, f"algo.e0={e0}", f"algo.te={te}", f"hydra.run.dir={root / 'sequential' / str(index)}"],
                   root / "cache_sequential", root / f"sequential_{index}.log")
        sequential_walls.append(wall)
        log(f"sequential {index + 1}/{len(points)} (E0 {e0}, T_E {te}): {wall:.1f} s")

    def summaries(side: str) -> list[dict]:
        return [json.loads((root / side / str(i) / "summary.json").read_text()) for i in range(len(points))]

    vector, sequential = summaries("vectorized"), summaries("sequential")
    identical = sum(
        (root / "vectorized" / str(i) / "evaluations.csv").read_text()
        == (root / "sequential" / str(i) / "evaluations.csv").read_text()
        for i in range(len(points))
    )
    sequential_wall = sum(sequential_walls)
    import jax

    result = {
        "benchmark": "sweep_vectorized_vs_sequential",
        **provenance(),
        "env": args.env,
        "points": len(points),
        "grid": {"algo.e0": list(E0S), "algo.te": list(TES)},
        "env_steps_per_point": vector[0]["env_steps"],
        "extra_overrides": args.extra,
        "vectorized_wall_s": round(vector_wall, 1),
        "sequential_wall_s": round(sequential_wall, 1),
        "ratio": round(vector_wall / sequential_wall, 3),
        "target_ratio": TARGET_RATIO,
        "meets_target": vector_wall / sequential_wall <= TARGET_RATIO,
        "vectorized_compile_s": round(vector[0]["compile_s"], 1),
        "vectorized_train_s": round(vector[0]["train_s"], 1),
        "sequential_compile_s": [round(s["compile_s"], 1) for s in sequential],
        "sequential_train_s_total": round(sum(s["train_s"] for s in sequential), 1),
        "train_ratio": round(vector[0]["train_s"] / sum(s["train_s"] for s in sequential), 3),
        "sequential_wall_s_each": [round(w, 1) for w in sequential_walls],
        "identical_evaluations": f"{identical}/{len(points)}",
        "final_returns_vectorized": [round(s["final_return"], 2) for s in vector],
        "final_returns_sequential": [round(s["final_return"], 2) for s in sequential],
        "devices": [str(d) for d in jax.devices()],
        "cpu_count": os.cpu_count(),
        "machine": platform.machine(),
        "run_folders": str(root),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
