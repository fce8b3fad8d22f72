"""Does our SAC's rate change during training? Session 11's check of bench_sac's halfcheetah runs, which slowed
after about 1.2e5 steps (2 devices) while Brax's did not.

Our SAC at bench_sac.py's settings (64 envs, one update of batch 256 per vector step, learning after 10240 steps,
15625 buffer rows per env, 256-256, target entropy -|A|/2), 32-cycle chunks compiled as train.py compiles them
(donated), no evaluation: the env steps/s of every chunk, and on the state after 11 chunks and on the final state,
collection alone and 32 updates alone (median of 4 rounds, ms per vector step). Prints one JSON line.

    PYTHONPATH=. python benchmarks/sac_rate_over_training.py [--env halfcheetah] [--steps 200000] [--host-devices 2]

Session 11, halfcheetah, 2 devices, 2e5 steps: 1028-1180 env steps/s in every chunk (no trend) after the
first 2e4 steps; collection 45.5 -> 44.4 and the update 11.25 -> 11.1 ms per vector step (early -> final state),
measured with this script's first version (the same programs, printing as it went); this version was run at 32768
steps (1053-1508 env steps/s per chunk).
"""

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from train_compare import use_host_devices  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="halfcheetah")
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--host-devices", type=int, default=2)
    args = parser.parse_args()
    use_host_devices(args.host_devices)
    import jax
    import numpy as np

    import envs
    from susacer_jax.algos import sac

    env = envs.make(args.env, "generalized", 64, 1000, spread=True)
    hyper = sac.make_hyper(e0=1.0, te=1.0, actor_lr=3e-4, critic_lr=3e-4, alpha_lr=3e-4, tau=0.005, gamma=0.99,
                           reward_scale=1.0)
    base = dict(capacity_per_env=15625, target_entropy=-0.5 * env.action_size, init_alpha=1.0)
    agent = sac.make_sac(env, sac.SacConfig(learning_starts=10240, **base))
    collector = sac.make_sac(env, sac.SacConfig(learning_starts=10**9, **base))  # the same shapes, never learns
    state = jax.jit(agent.init)(jax.random.PRNGKey(0), hyper)
    layout = jax.tree.map(lambda x: x.sharding, state)
    shardings = {"in_shardings": (layout,), "out_shardings": (layout, env.layout.whole)} if env.layout else {}

    def compiled(fn):
        return jax.jit(fn, donate_argnums=0, **shardings).lower(state).compile()

    chunk = compiled(lambda s: agent.train_chunk(s, 32))
    collect = compiled(lambda s: collector.train_chunk(s, 32))
    updates = compiled(lambda s: jax.lax.scan(lambda s, _: agent.update(s), s, None, length=32))

    def probe(s):
        out = {}
        for name, fn in (("collect", collect), ("update", updates)):
            copy = jax.device_put(jax.tree.map(np.asarray, s), layout)  # the chunk donates its input
            copy = jax.block_until_ready(fn(copy)[0])
            times = []
            for _ in range(4):
                start = time.perf_counter()
                copy = jax.block_until_ready(fn(copy)[0])
                times.append(time.perf_counter() - start)
            out[f"{name}_ms_per_vector_step"] = float(np.median(times)) / 32 * 1e3
        return out

    rates, probes = [], {}
    for index in range(args.steps // (64 * 32)):
        start = time.perf_counter()
        state, metrics = chunk(state)
        jax.block_until_ready(metrics)
        rates.append(32 * 64 / (time.perf_counter() - start))
        if index == 10:
            probes["after_11_chunks"] = probe(state)
    probes["final"] = probe(state)
    print(json.dumps({"benchmark": "sac_rate_over_training", "env": args.env, "devices": env.devices,
                      "steps": args.steps, "env_steps_per_s_by_chunk": [round(r) for r in rates], **probes}))


if __name__ == "__main__":
    main()
