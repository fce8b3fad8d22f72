"""Training throughput on the PyBullet host backend against its parts, and the paper-run time it implies.

For HopperBulletEnv-v0 with 1 and with 8 environments at the paper's replay ratio (one update of batch 256, n 4,
per environment step), in one run:
- raw: the host vector env stepping random actions in a plain Python loop (``VecEnv.raw_step``);
- update: one SusACER update at Hopper's shapes (bench_update.time_update);
- train: the real trainer (``experiment=paper_hopper``) in env steps/s over the chunks after learning started.
overhead = train time per env step / (raw time per env step + update time) - 1 (target <= 0.2). With 1 env the
trainer's rate is also set against the authors' released code (42 steps/s) and sbx SAC (287 steps/s), measured on a
machine like this one (shared/reference/peer_speed.md), and turned into hours for a 3e6-step paper run.
Prints one JSON line.

    python benchmarks/bench_host_loop.py [--steps 6000] [--learning-starts 1000]
"""

import argparse
import csv
import json
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np
from hydra import compose, initialize_config_dir

import envs
from envs import host_env
from susacer_jax.train import train

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_update import time_update  # noqa: E402

CONFIG_DIR = str(Path(__file__).resolve().parents[1] / "configs")
RELEASED_CODE_STEPS_PER_S, SBX_SAC_STEPS_PER_S, PAPER_STEPS = 42.0, 287.0, 3_000_000


def raw_rate(num_envs: int, steps: int = 2000) -> float:
    venv = envs.make("hopper", "pybullet", num_envs)
    physics = venv.reset(jax.random.PRNGKey(0)).physics
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, num_envs, venv.action_size)).astype(np.float32)
    start = time.perf_counter()
    for t in range(steps):
        physics = venv.raw_step(physics, actions[t])
    rate = steps * num_envs / (time.perf_counter() - start)
    host_env.close_all()
    return rate


def train_rate(num_envs: int, steps: int, learning_starts: int) -> float:
    overrides = ["experiment=paper_hopper", f"num_envs={num_envs}", f"total_timesteps={steps}",
                 f"eval.interval={(steps - learning_starts) // 2}", f"algo.learning_starts={learning_starts}",
                 "eval.episodes=1", "env.episode_length=200", "logger.progress=false"]
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("config", overrides=overrides)
    with tempfile.TemporaryDirectory() as run_dir:
        train(cfg, run_dir, log=lambda *_: None)
        with open(Path(run_dir) / "metrics.csv") as f:
            rows = list(csv.DictReader(f))
    host_env.close_all()
    first, last = rows[0], rows[-1]  # rows[0] holds the warm-up; the later chunks learn at every step
    return (int(last["step"]) - int(first["step"])) / (float(last["train_s"]) - float(first["train_s"]))


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=6000)
    parser.add_argument("--learning-starts", type=int, default=1000)
    args = parser.parse_args()
    update_ms = time_update(4, 100, obs_dim=15, action_dim=3)["update_ms"]
    result = {"benchmark": "host_loop", "env": "HopperBulletEnv-v0", "n": 4, "batch": 256,
              "update_ms": update_ms}
    for num_envs in (1, 8):
        raw = raw_rate(num_envs)
        trained = train_rate(num_envs, args.steps, args.learning_starts)
        expected_s_per_step = 1 / raw + update_ms / 1e3  # one update per environment step
        result[f"envs{num_envs}"] = {"raw_env_steps_per_s": raw, "train_env_steps_per_s": trained,
                                     "overhead": (1 / trained) / expected_s_per_step - 1}
    paper_rate = result["envs1"]["train_env_steps_per_s"]
    result.update({
        "target_overhead": 0.2,
        "vs_released_code": paper_rate / RELEASED_CODE_STEPS_PER_S, "target_vs_released_code": 10.0,
        "vs_sbx_sac": paper_rate / SBX_SAC_STEPS_PER_S, "target_vs_sbx_sac": 1.5,
        "paper_run_hours": PAPER_STEPS / paper_rate / 3600, "target_paper_run_hours": 2.0,
    })
    print(json.dumps(result))


if __name__ == "__main__":
    main()
