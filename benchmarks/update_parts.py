"""Where one SusACER update's time goes, at bench_update.py's shapes (batch 256, Ant 28/8, 256-256 tanh), on one
CPU device: the whole update, its sampling (trajectory starts and the gathered windows), the starts alone, the
gradients on a fixed minibatch, the two Adam steps, and the networks alone (bench_update.networks_scan). Each is a
compiled scan of ``--iters`` iterations; all are timed in alternating rounds; reported: ms per iteration, best over
the rounds. Prints one JSON line.

    PYTHONPATH=. python benchmarks/update_parts.py [--n 4] [--iters 100] [--rounds 5]

Session 12, n 4, two runs (the first with this script's first version, which did not donate): update 7.92 / 6.07,
sampling 0.47 / 0.44, starts 0.39 / 0.42, gradients 7.20 / 5.83, Adam 0.19 / 0.19, networks 6.56 / 5.90 ms.
"""

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from train_compare import use_host_devices  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=4)
    parser.add_argument("--iters", type=int, default=100)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    use_host_devices(1)
    import jax
    import jax.numpy as jnp
    from bench_update import ACTION_DIM, BATCH, OBS_DIM, filled_state, networks_scan, scan_timer, update_agent
    from measure import cpu_description, interleaved_seconds

    from susacer_jax import replay

    agent = update_agent(args.n, ACTION_DIM)
    state = filled_state(agent, OBS_DIM, ACTION_DIM)
    fixed_batch = agent.sample_minibatch(state.replay, jax.random.PRNGKey(0), BATCH)
    nudge = lambda params, grads: jax.tree.map(lambda p, g: p - 1e-9 * g, params, grads)  # noqa: E731

    def update(s, _):
        return agent.update(s)[0], None

    def sampling(carry, _):
        s, total = carry
        key, sample_key = jax.random.split(s.key)
        batch = agent.sample_minibatch(s.replay, sample_key, BATCH)
        return (s._replace(key=key), total + jnp.sum(batch.data.reward) + jnp.sum(batch.data.obs)), None

    def starts(carry, _):
        s, total = carry
        key, sample_key = jax.random.split(s.key)
        row, env = replay.sample_starts(s.replay, sample_key, BATCH, args.n)
        return (s._replace(key=key), total + jnp.sum(row) + jnp.sum(env)), None

    def gradients(s, _):
        actor_grads, critic_grads, _ = agent.gradients(s, fixed_batch)
        return s._replace(actor_params=nudge(s.actor_params, actor_grads),
                          critic_params=nudge(s.critic_params, critic_grads)), None

    def adam(s, _):
        actor_params, actor_opt = agent._adam_step(s.actor_params, s.actor_opt_state,
                                                   jax.tree.map(lambda p: 1e-3 * p, s.actor_params), s.hyper.actor_lr)
        critic_params, critic_opt = agent._adam_step(s.critic_params, s.critic_opt_state,
                                                     jax.tree.map(lambda p: 1e-3 * p, s.critic_params),
                                                     s.hyper.critic_lr)
        return s._replace(actor_params=actor_params, actor_opt_state=actor_opt, critic_params=critic_params,
                          critic_opt_state=critic_opt), None

    def fresh():  # each timer donates its carry (as train.py's chunk does), so each gets its own copy
        return filled_state(agent, OBS_DIM, ACTION_DIM)

    parts = {"update": (update, fresh()), "sampling": (sampling, (fresh(), jnp.float32(0))),
             "starts": (starts, (fresh(), jnp.int32(0))), "gradients": (gradients, fresh()), "adam": (adam, fresh()),
             "networks": networks_scan(args.n)}
    timers = {name: scan_timer(body, carry, args.iters) for name, (body, carry) in parts.items()}
    seconds = interleaved_seconds(timers, args.rounds)
    print(json.dumps({"benchmark": "update_parts", "n": args.n, "cpu": cpu_description(), "rounds": args.rounds,
                      **{f"{name}_ms": 1e3 * min(s) / args.iters for name, s in seconds.items()}}))


if __name__ == "__main__":
    main()
