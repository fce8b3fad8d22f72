"""One episode of a run's policy as an HTML viewer (Brax backends): the episode (mean action, from a reset drawn
from ``seed``, up to its end or the time limit) is drawn with Brax's viewer (``brax.io.html``), one frame per
environment step plus the start. The page loads three.js and Brax's viewer script from public CDNs, so it needs a
network connection when opened in a browser."""

from pathlib import Path

import jax
import jax.numpy as jnp
from omegaconf import OmegaConf

import envs
from envs.brax_env import import_brax, load_brax_env
from susacer_jax.config import ConfigError
from susacer_jax.files import write_atomic
from susacer_jax.run.policy import load_policy


def episode_states(policy, seed: int) -> tuple[list, float]:
    """(pipeline states [length + 1], undiscounted return) of one mean-action episode on the bare Brax env."""
    brax_env = load_brax_env(policy.cfg.env.name, policy.env.backend, policy.env.time_scale)
    reset, step = jax.jit(brax_env.reset), jax.jit(brax_env.step)
    act = jax.jit(lambda params, obs: jnp.clip(policy.agent.mean_action(params, obs), -1.0, 1.0))
    state = reset(jax.random.PRNGKey(seed))
    states, episode_return = [state.pipeline_state], 0.0
    for _ in range(policy.env.episode_length):
        state = step(state, act(policy.actor_params, state.obs))
        states.append(state.pipeline_state)
        episode_return += float(state.reward)
        if float(state.done) > 0.5:
            break
    return states, episode_return


def render_run(run_dir: str | Path, out: str | Path | None = None, step: int | None = None, seed: int | None = None,
               backend: str | None = None, log=print) -> Path:
    """Render one episode of the run's checkpoint to an HTML file; returns its path."""
    run_dir = Path(run_dir)
    config_path = run_dir / "config.yaml"
    if backend is None and config_path.is_file():
        backend = OmegaConf.load(config_path).env.backend
    if backend is not None and backend not in envs.BRAX_BACKENDS:  # checked before a host simulator starts
        raise ConfigError(f"env.backend={backend!r}: render needs a Brax backend ({', '.join(envs.BRAX_BACKENDS)});"
                          f" pass --backend to render the policy on one")
    policy = load_policy(run_dir, step, backend, num_envs=1, log=log)
    seed = policy.cfg.seed if seed is None else seed
    states, episode_return = episode_states(policy, seed)
    sys_ = load_brax_env(policy.cfg.env.name, policy.env.backend, policy.env.time_scale).sys
    import_brax()  # brax.io.html imports brax; quietly first (envs/brax_env.py)
    from brax.io import html

    page = html.render(sys_, [jax.device_get(s) for s in states], height="100vh", colab=False)
    out = Path(out) if out is not None else run_dir / "episode.html"
    out.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(out, page)
    log(f"{out} | {policy.cfg.env.name} ({policy.env.backend}) | checkpoint step {policy.checkpoint.step} | seed "
        f"{seed} | {len(states) - 1} steps | return {episode_return:.2f}")
    return out
