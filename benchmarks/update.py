"""One SusACER update at the paper's shapes against the FLOP floor of this machine, and where its time goes.

Shapes: batch 256, n in {4, 8}, MLPs 256-256 tanh, PyBullet Ant's dimensions (obs 28, action 8). The update is
sample (agent-step starts) + importance weights + advantages + actor and critic gradients at s_0 + two Adam steps.
Two measurements, each printing one JSON line:

``floor``: the update against three references timed in the same alternating rounds (the order rotating), so
that the floor and the update sample the same stretch of this shared, noisy machine. Reported: best against best
(``ratio_to_floor``) and the median over rounds of each round's time against that round's floor (``*_median``).
Target: update <= 1.5x the floor.

- The floor: the dense-matmul FLOPs an update must do when only s_0 / a_0 carry gradients (forward of the actor at
  n observations, the critic at n + 1, and one backward pass of each at s_0), divided by this machine's dense
  float32 matmul rate measured in the same run.
- The network arithmetic alone: the same actor and critic evaluations the update does (vjp at s_0 with its
  backward, plain forwards at the other observations; tanh included), with nothing else: no sampling, no losses, no
  Adam. That is what XLA's CPU matmuls and activations need at these shapes, a lower bound on the whole update as
  XLA compiles it; if it is already above 1.5x the floor, no change to the update can meet the target here.
- The shape floor: every matmul of the floor (``update_matmul_shapes``) timed alone, in a chain of matmuls at its
  own shape, and the times summed. The floor assumes the rate of large square matmuls for all of them; the
  update's are skinny ([1024, 28] @ [28, 256], [1280, 256] @ [256, 1], the backward at 256 rows), and XLA's CPU
  matmuls run those slower. The shape floor takes the forward pass at all of a network's observations as one
  matmul (the update does two: s_0, then the rest), so it is the lower of the two. It is what the update's matmuls
  cost on this machine one after another; XLA may run independent ones side by side (the actor's and the
  critic's), which the networks-alone program does, so that program can come in below the shape floor.

The update runs as the trainer runs it on this machine: with one CPU device per core (``--host-devices``, default
every core, as ``train.py`` sets up) the buffer is split by environment over the devices and each device samples
and differentiates its share of the minibatch (``off_policy.minibatch_gradients``); the networks alone are split
the same way. ``--host-devices 1`` times the one-device update.

``parts``: where one update's time goes, on one CPU device (``--n``, default 4): the whole update, its sampling
(trajectory starts and the gathered windows), the starts alone, the gradients on a fixed minibatch, the two Adam
steps, and the networks alone (as in ``floor``). Each is a compiled scan of ``--iters`` iterations; all are timed in
alternating rounds; reported: ms per iteration, best over the rounds.

    PYTHONPATH=. python benchmarks/update.py floor [--iters 100] [--rounds 10] [--host-devices N]
    PYTHONPATH=. python benchmarks/update.py parts [--n 4] [--iters 100] [--rounds 5]
"""


import argparse
import json
import types

import jax
import jax.numpy as jnp
import numpy as np
from measure import interleaved_seconds, provenance, stopwatch, use_host_devices

from envs import sharding
from susacer_jax.algos.acer import AcerConfig, TrainState, make_acer, make_hyper
from susacer_jax.algos.parallel import keep_split
from susacer_jax.core import replay as replay_lib
from susacer_jax.core.sustain import init_sustain_state

OBS_DIM, ACTION_DIM, HIDDEN, BATCH = 28, 8, (256, 256), 256
NUM_ENVS = 64  # environment columns of the buffer (the trainer's num_envs)


def update_matmul_shapes(n: int, batch: int, obs_dim: int = OBS_DIM, action_dim: int = ACTION_DIM,
                         hidden: tuple[int, ...] = HIDDEN) -> list[tuple[int, int, int]]:
    """(rows, contraction, columns) of every dense matmul one update must do, when only s_0 / a_0 carry gradients.

    Per layer (fan_in -> fan_out) of the actor (obs -> hidden -> action_dim) and the critic (obs -> hidden -> 1): the
    forward pass at every observation the update reads, as one matmul (batch * n rows for the actor, batch * (n + 1)
    for the critic, the bootstrap observation included); and the backward pass at s_0 alone (batch rows): the weight
    gradient (fan_in, batch, fan_out), and the input gradient (batch, fan_out, fan_in) for every layer but the first.
    Biases and activations are not counted.
    """
    shapes = []
    for output, evaluations in ((action_dim, n), (1, n + 1)):
        sizes = [obs_dim, *hidden, output]
        for layer, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
            shapes.append((batch * evaluations, fan_in, fan_out))
            shapes.append((fan_in, batch, fan_out))
            if layer > 0:
                shapes.append((batch, fan_out, fan_in))
    return shapes


def update_floor_flops(n: int, batch: int, obs_dim: int = OBS_DIM, action_dim: int = ACTION_DIM) -> int:
    """Dense FLOPs of one update: 2 * rows * contraction * columns summed over :func:`update_matmul_shapes`."""
    shapes = update_matmul_shapes(n, batch, obs_dim, action_dim)
    return sum(2 * rows * inner * columns for rows, inner, columns in shapes)


def matmul_timer(size: int = 1024, iters: int = 20):
    """A compiled chain of ``iters`` dense float32 size x size matmuls: returns (run, flops); ``run()`` times one
    call in seconds."""
    a = jax.random.normal(jax.random.PRNGKey(0), (size, size)) / np.sqrt(size)
    chain = jax.jit(lambda x: jax.lax.fori_loop(0, iters, lambda _, y: y @ a, x)).lower(a).compile()
    chain(a).block_until_ready()
    return stopwatch(lambda: chain(a).block_until_ready()), 2 * size**3 * iters


def shape_timer(rows: int, inner: int, columns: int, flops_per_call: float = 2e8):
    """A compiled chain of float32 [rows, inner] @ [inner, columns] matmuls at one shape: returns (run, matmuls);
    ``run()`` times one call (``matmuls`` matmuls) in seconds.

    Each matmul's right operand moves by a tiny multiple of the column maxima of the last product, so that XLA can
    neither hoist the matmul out of the loop nor skip one. That extra work is rows * columns + inner * columns
    operations against the matmul's rows * inner * columns multiply-adds, a share of 1 / inner + 1 / rows: under 5%
    for every shape of the update except [256, 1] @ [1, 256] (the critic's last input gradient), where it doubles
    a matmul of 0.02 ms. ``matmuls`` is chosen so that a call does about ``flops_per_call`` FLOPs.
    """
    matmuls = max(1, round(flops_per_call / (2 * rows * inner * columns)))
    left = jax.random.normal(jax.random.PRNGKey(0), (rows, inner))
    right = jax.random.normal(jax.random.PRNGKey(1), (inner, columns)) / np.sqrt(inner)

    def chain(left, right):
        return jax.lax.fori_loop(0, matmuls, lambda _, w: w + 1e-9 * jnp.max(left @ w, axis=0), right)

    compiled = jax.jit(chain).lower(left, right).compile()
    compiled(left, right).block_until_ready()
    return stopwatch(lambda: compiled(left, right).block_until_ready()), matmuls


def shape_name(shape: tuple[int, int, int]) -> str:
    """"rowsxinnerxcolumns", the key of one matmul shape in the JSON line."""
    return "x".join(map(str, shape))


def filled_state(agent, obs_dim: int, action_dim: int, rows: int = 20_000) -> TrainState:
    """A train state whose buffer holds ``rows`` random steps (a quarter of them agent steps), as after warm-up,
    spread over ``agent.env.num_envs`` environment columns and laid out as the trainer lays it out (split by
    environment over the CPU devices when the agent's env has a layout)."""
    keys = jax.random.split(jax.random.PRNGKey(1), 6)
    num_envs = agent.env.num_envs
    shape = (rows // num_envs, num_envs)
    data = replay_lib.Transition(
        obs=jax.random.normal(keys[0], shape + (obs_dim,)),
        action=jax.random.normal(keys[1], shape + (action_dim,)),
        reward=jax.random.normal(keys[2], shape),
        terminated=jax.random.uniform(keys[3], shape) < 0.002,
        truncated=jnp.zeros(shape, bool),
        next_obs=jax.random.normal(keys[4], shape + (obs_dim,)),
        new=jax.random.uniform(keys[5], shape) < 0.25,
        forced=jnp.zeros(shape, bool),
        log_prob=jnp.full(shape, -5.0),
        p=jnp.full(shape, 0.5),
    )
    buffer = replay_lib.ReplayState(data=data, cursor=jnp.zeros((), jnp.int32), size=jnp.asarray(shape[0], jnp.int32))
    obs = jnp.zeros((1, obs_dim))
    actor_params = agent.actor.init(jax.random.PRNGKey(2), obs)
    critic_params = agent.critic.init(jax.random.PRNGKey(3), obs)
    state = TrainState(
        actor_params=actor_params,
        critic_params=critic_params,
        actor_opt_state=agent.optimizer.init(actor_params),
        critic_opt_state=agent.optimizer.init(critic_params),
        replay=buffer,
        env_state=None,
        sustain=init_sustain_state(num_envs, action_dim),
        episode_return=jnp.zeros((num_envs,)),
        env_steps=jnp.asarray(20_000, jnp.int32),
        updates=jnp.zeros((), jnp.int32),
        key=jax.random.PRNGKey(4),
        hyper=make_hyper(e0=2.0, te=3e5, actor_lr=3e-5, critic_lr=1e-4, b=3.0, sigma0=0.4, gamma=0.99,
                         bound_penalty=0.1),
    )
    if agent.env.layout is not None:  # the buffer split by environment, everything else whole on every device
        state = jax.device_put(state, agent.env.layout.whole)
        state = state._replace(replay=keep_split(agent.env, state.replay))
    return state


def update_agent(n: int, action_dim: int):
    """SusACER at the benchmark's shapes. The update needs no environment, only its action size, its number of
    environment columns and their layout: NUM_ENVS columns, split over this process's CPU devices as the trainer
    splits a run's environments (``envs.sharding.env_layout``; None on one device), so that on several devices the
    update runs data parallel as in training (``off_policy.minibatch_gradients``)."""
    spec = types.SimpleNamespace(action_size=action_dim, num_envs=NUM_ENVS, layout=sharding.env_layout(NUM_ENVS))
    return make_acer(spec, AcerConfig(n=n, batch_size=BATCH, hidden_sizes=HIDDEN))


def scan_timer(body, carry, iters: int):
    """A jitted ``lax.scan(body, carry, length=iters)``, compiled and run once: returns ``run``, which times one
    call in seconds, each call continuing from the last one's carry. Compiled as ``train.py`` compiles its chunk:
    the carry donated and kept in its layout."""
    layout = jax.tree.map(lambda x: x.sharding, carry)
    compiled = jax.jit(lambda c: jax.lax.scan(body, c, None, length=iters)[0], donate_argnums=0,
                       in_shardings=(layout,), out_shardings=layout).lower(carry).compile()
    state = {"carry": jax.block_until_ready(compiled(carry))}

    def step():
        state["carry"] = jax.block_until_ready(compiled(state["carry"]))

    return stopwatch(step)


def best_scan_seconds(body, carry, iters: int, repeats: int = 5) -> float:
    """Best of ``repeats`` wall times (s) of :func:`scan_timer`'s scan."""
    run = scan_timer(body, carry, iters)
    return min(run() for _ in range(repeats))


def update_scan(n: int, obs_dim: int = OBS_DIM, action_dim: int = ACTION_DIM):
    """(body, carry) of a scan of SusACER updates on a filled buffer."""
    agent = update_agent(n, action_dim)
    return (lambda s, _: agent.update(s)), filled_state(agent, obs_dim, action_dim)


def networks_scan(n: int, obs_dim: int = OBS_DIM, action_dim: int = ACTION_DIM):
    """(body, carry) of a scan of the update's network evaluations alone (see the module docstring).

    Per iteration: actor vjp at [B] s_0 and forward at [B, n - 1] later observations; critic vjp at [B] s_0 and
    forward at [B, n] (the later observations and the bootstrap one); the two backwards with unit cotangents. On
    several devices each device evaluates its share of the batch and the gradients are averaged, as the update's.
    """
    agent = update_agent(n, action_dim)
    layout = agent.env.layout
    keys = jax.random.split(jax.random.PRNGKey(5), 3)
    obs = jax.random.normal(keys[0], (n + 1, BATCH, obs_dim))  # [n + 1, B, obs_dim]: split along B
    params = (agent.actor.init(keys[1], obs[0, :1]), agent.critic.init(keys[2], obs[0, :1]))

    def gradients(obs, params):
        actor_params, critic_params = params
        mean, actor_vjp = jax.vjp(lambda p: agent.actor.apply(p, obs[0]), actor_params)
        later_means = agent.actor.apply(actor_params, obs[1:n])
        value, critic_vjp = jax.vjp(lambda p: agent.critic.apply(p, obs[0]), critic_params)
        later_values = agent.critic.apply(critic_params, obs[1:])
        # The cotangents depend on every forward, so none of them is dead code.
        (actor_grads,) = actor_vjp(jnp.ones_like(mean) + 1e-9 * jnp.sum(later_means))
        (critic_grads,) = critic_vjp(jnp.ones_like(value) + 1e-9 * jnp.sum(later_values))
        return actor_grads, critic_grads

    def evaluate(carry, _):
        params, obs = carry
        if layout is None:
            actor_grads, critic_grads = gradients(obs, params)
        else:
            actor_grads, critic_grads = sharding.mean_over_devices(
                lambda columns, whole, device: gradients(columns, whole), layout, obs, params)
        step = lambda p, g: p - 1e-9 * g  # noqa: E731  (keeps the parameters moving, as updates do)
        actor_params, critic_params = params
        params = (jax.tree.map(step, actor_params, actor_grads), jax.tree.map(step, critic_params, critic_grads))
        return (params, obs), None

    if layout is not None:
        obs, params = jax.device_put(obs, layout.stacked), jax.device_put(params, layout.whole)
    return evaluate, (params, obs)


def time_update(n: int, iters: int, obs_dim: int = OBS_DIM, action_dim: int = ACTION_DIM) -> dict:
    """Best-of-5 milliseconds per update (a scan of ``iters`` updates) and the update's floor GFLOP."""
    best = best_scan_seconds(*update_scan(n, obs_dim, action_dim), iters)
    return {"update_ms": 1e3 * best / iters, "floor_gflop": update_floor_flops(n, BATCH, obs_dim, action_dim) / 1e9}


def floor(args) -> dict:
    devices = use_host_devices(args.host_devices)
    matmul, matmul_flops = matmul_timer()
    timers = {"matmul": matmul}
    shapes = {n: update_matmul_shapes(n, BATCH) for n in (4, 8)}
    matmuls_per_call = {}
    for n in (4, 8):
        timers[f"n{n}_update"] = scan_timer(*update_scan(n), args.iters)
        timers[f"n{n}_networks"] = scan_timer(*networks_scan(n), args.iters)
    for shape in dict.fromkeys(shapes[4] + shapes[8]):  # each shape once, in the order the update meets it
        timers[shape_name(shape)], matmuls_per_call[shape] = shape_timer(*shape)
    seconds = {name: np.array(s) for name, s in interleaved_seconds(timers, args.rounds).items()}
    # [rounds] seconds per matmul of each shape
    per_matmul = {shape: seconds[shape_name(shape)] / count for shape, count in matmuls_per_call.items()}
    rate = matmul_flops / seconds["matmul"].min()
    round_rates = matmul_flops / seconds["matmul"]  # [rounds] the matmul rate of each round
    result = {"benchmark": "update", "batch": BATCH, "obs_dim": OBS_DIM, "action_dim": ACTION_DIM,
              "hidden": list(HIDDEN), **provenance(), "host_devices": devices,
              "rounds": args.rounds, "matmul_gflops": rate / 1e9,
              "matmul_gflops_median": float(np.median(round_rates)) / 1e9,
              "matmul_gflops_by_shape": {shape_name(shape): 2 * np.prod(shape) / s.min() / 1e9
                                         for shape, s in per_matmul.items()}}
    for n in (4, 8):
        floor_flops = update_floor_flops(n, BATCH)
        update_s, networks_s = seconds[f"n{n}_update"] / args.iters, seconds[f"n{n}_networks"] / args.iters
        floor_ms = 1e3 * floor_flops / rate
        # The same matmuls, each timed alone at its own shape: [rounds] seconds, summed per round.
        shape_floor_s = sum(per_matmul[shape] for shape in shapes[n])
        result[f"n{n}"] = {
            "update_ms": 1e3 * update_s.min(),
            "floor_gflop": floor_flops / 1e9,
            "floor_ms": floor_ms,
            "ratio_to_floor": 1e3 * update_s.min() / floor_ms,  # best against best
            # each round's update against the same round's floor: the spread shows the machine's noise
            "ratio_to_floor_median": float(np.median(update_s * round_rates / floor_flops)),
            "networks_only_ms": 1e3 * networks_s.min(),
            "networks_only_ratio_to_floor": 1e3 * networks_s.min() / floor_ms,
            "networks_only_ratio_to_floor_median": float(np.median(networks_s * round_rates / floor_flops)),
            "shape_floor_ms": 1e3 * sum(float(per_matmul[shape].min()) for shape in shapes[n]),
            "shape_floor_ratio_to_floor_median": float(np.median(shape_floor_s * round_rates / floor_flops)),
            "ratio_to_shape_floor_median": float(np.median(update_s / shape_floor_s)),
        }
    result["target_ratio_to_floor"] = 1.5
    return result


def parts(args) -> dict:
    use_host_devices(1)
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
        row, env = replay_lib.sample_starts(s.replay, sample_key, BATCH, args.n)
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

    programs = {"update": (update, fresh()), "sampling": (sampling, (fresh(), jnp.float32(0))),
                "starts": (starts, (fresh(), jnp.int32(0))), "gradients": (gradients, fresh()),
                "adam": (adam, fresh()), "networks": networks_scan(args.n)}
    timers = {name: scan_timer(body, carry, args.iters) for name, (body, carry) in programs.items()}
    seconds = interleaved_seconds(timers, args.rounds)
    return {"benchmark": "update_parts", "n": args.n, **provenance(), "rounds": args.rounds,
            **{f"{name}_ms": 1e3 * min(s) / args.iters for name, s in seconds.items()}}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    measurements = parser.add_subparsers(dest="part", required=True)
    p = measurements.add_parser("floor", help="the update against its FLOP floor, shape floor and networks alone")
    p.add_argument("--iters", type=int, default=100)
    p.add_argument("--rounds", type=int, default=10)
    p.add_argument("--host-devices", type=int, default=sharding.core_count(),
                   help="CPU devices of this process (default: one per core, as the trainer runs); with 2 or "
                        "more the update runs data parallel over them, as in training; 1: one device")
    p = measurements.add_parser("parts", help="where one update's time goes, on one device")
    p.add_argument("--n", type=int, default=4)
    p.add_argument("--iters", type=int, default=100)
    p.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    print(json.dumps({"floor": floor, "parts": parts}[args.part](args)))


if __name__ == "__main__":
    main()
