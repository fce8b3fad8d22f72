"""Write an HTML viewer of one episode of a run's policy: ``python -m susacer_jax.render RUN_DIR [out=PATH]
[checkpoint=STEP] [seed=S] [env.backend=B]``.

Brax backends only: the episode (mean action, from a reset drawn from ``seed``, up to its end or the time limit)
is rendered with Brax's HTML viewer (``brax.io.html``), one frame per environment step plus the start, into
``RUN_DIR/episode.html`` by default. The page loads three.js and Brax's viewer script from public CDNs, so it
needs a network connection when opened in a browser.
"""

import sys
from collections.abc import Sequence
from pathlib import Path

from susacer_jax.config import ConfigError
from susacer_jax.evaluate import _int_option, load_policy, parse_args, run_cli

OPTIONS = ("out", "checkpoint", "seed", "env.backend")


def episode_states(policy, seed: int) -> tuple[list, float]:
    """(pipeline states [length + 1], undiscounted return) of one mean-action episode on the bare Brax env."""
    import jax
    import jax.numpy as jnp

    from envs.brax_env import load_brax_env

    brax_env = load_brax_env(policy.cfg.env.name, policy.env.backend)
    reset, step = jax.jit(brax_env.reset), jax.jit(brax_env.step)
    act = jax.jit(lambda params, obs: jnp.clip(policy.agent.mean_action(params, obs), -1.0, 1.0))
    state = reset(jax.random.PRNGKey(seed))
    states, episode_return = [state.pipeline_state], 0.0
    for _ in range(policy.cfg.env.episode_length):
        state = step(state, act(policy.actor_params, state.obs))
        states.append(state.pipeline_state)
        episode_return += float(state.reward)
        if float(state.done) > 0.5:
            break
    return states, episode_return


def render_run(run_dir: str | Path, out: str | Path | None = None, step: int | None = None, seed: int | None = None,
               backend: str | None = None, log=print) -> Path:
    """Render one episode of the run's checkpoint to an HTML file; returns its path."""
    import jax
    from brax.io import html
    from omegaconf import OmegaConf

    import envs
    from envs.brax_env import load_brax_env
    from susacer_jax.files import write_atomic

    run_dir = Path(run_dir)
    config_path = run_dir / "config.yaml"
    if backend is None and config_path.is_file():
        backend = OmegaConf.load(config_path).env.backend
    if backend is not None and backend not in envs.BRAX_BACKENDS:  # checked before a host simulator starts
        raise ConfigError(f"env.backend={backend!r}: render needs a Brax backend ({', '.join(envs.BRAX_BACKENDS)});"
                          f" pass env.backend=... to render the policy on one")
    policy = load_policy(run_dir, step, backend, num_envs=1, log=log)
    seed = policy.cfg.seed if seed is None else seed
    states, episode_return = episode_states(policy, seed)
    sys_ = load_brax_env(policy.cfg.env.name, policy.env.backend).sys
    page = html.render(sys_, [jax.device_get(s) for s in states], height="100vh", colab=False)
    out = Path(out) if out is not None else run_dir / "episode.html"
    out.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(out, page)
    log(f"{out} | {policy.cfg.env.name} ({policy.env.backend}) | checkpoint step {policy.checkpoint.step} | seed "
        f"{seed} | {len(states) - 1} steps | return {episode_return:.2f}")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)

    def run():
        run_dir, values = parse_args(argv, OPTIONS, "python -m susacer_jax.render RUN_DIR [out=PATH] "
                                                    "[checkpoint=STEP] [seed=S] [env.backend=B]")
        render_run(run_dir, out=values.get("out"), step=_int_option(values, "checkpoint", 0),
                   seed=_int_option(values, "seed", 0), backend=values.get("env.backend"))

    return run_cli(argv, run)


if __name__ == "__main__":
    sys.exit(main())
