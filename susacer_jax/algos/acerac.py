"""ACERAC (Actor-Critic with Experience Replay and Autocorrelated aCtions; Łyskawa & Wawrzyński, "ACERAC: Efficient
reinforcement learning in fine time discretization", IEEE TNNLS 2022) as pure functions over one TrainState pytree.

The exploration noise is an AR(1) process per environment, a_t = mu(s_t) + xi_t with
xi_t = alpha xi_{t-1} + sqrt(1 - alpha^2) sigma eps_t, restarted at every episode start (a time limit included).
A replayed window of n steps (with the step before it) is corrected off-policy by one importance weight, the ratio
of the joint Gaussian densities of its noises under the current and the collecting actor; the critic is Q(s, u)
with a noise-carrying argument u; the actor follows the window's score weighted by the temporal difference plus a
Q path at the window's end. The mathematics is ``susacer_jax.core.autocorrelated``; this module is the glue
(docs/algorithm.md, "ACERAC").

What a step stores beyond ``replay.Transition``: the noise xi_t = a_t - mu_old(s_t) the collecting actor added,
in ``TrainState.noise_rows`` ([capacity_per_env, num_envs, action_dim]), written at the replay buffer's cursor each
step, so that row i of it belongs to row i of the buffer (split by environment on a split env as the buffer is).
The collecting actor's mean is rebuilt as mu_old = a - xi. The buffer itself, ``Transition`` and ``ReplayState``
are those of SusACER and SAC.

The loop is SusACER's (``off_policy``): a cycle collects ``vector_steps_per_cycle`` vector steps, then does
``updates_per_cycle`` gradient steps; numbers a sweep varies live in ``TrainState.hyper`` as arrays.
"""

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

from envs import EnvState, VecEnv
from susacer_jax.algos import off_policy, parallel
from susacer_jax.algos.common import swept_arrays
from susacer_jax.config import ConfigError, number, plan_networks, plan_replay
from susacer_jax.core import autocorrelated as ac
from susacer_jax.core import replay, sustain
from susacer_jax.core.distributions import gaussian_log_prob
from susacer_jax.core.networks import MLP, ActionCritic


@dataclasses.dataclass(frozen=True)
class AceracConfig:
    """Static settings: they fix array shapes or the program's structure, so changing one recompiles."""

    n: int = 2  # window length
    batch_size: int = 256
    hidden_sizes: tuple[int, ...] = (256, 256)
    activation: str = "tanh"
    capacity_per_env: int = 1_000_000
    learning_starts: int = 10_000  # environment steps, summed over environments
    updates_per_cycle: int = 1
    vector_steps_per_cycle: int = 1
    adam_eps: float = 1e-7  # the released code's Keras Adam default


class Hyper(NamedTuple):
    """Numbers a sweep varies, each a float32 array ([] for one run, [sweep] under vmap)."""

    alpha: jax.Array  # the noise's lag-1 autocorrelation, in [0, 1)
    sigma: jax.Array  # the noise's marginal std, in action units
    actor_lr: jax.Array
    critic_lr: jax.Array
    b: jax.Array  # soft truncation of the window's weight, b tanh(rho / b)
    gamma: jax.Array
    bound_penalty: jax.Array  # beta


def make_hyper(**values: float) -> Hyper:
    return swept_arrays(Hyper, **values)


class TrainState(NamedTuple):
    """Everything a run needs to continue."""

    actor_params: Any
    critic_params: Any
    actor_opt_state: Any
    critic_opt_state: Any
    replay: replay.ReplayState
    noise_rows: jax.Array  # [capacity_per_env, num_envs, action_dim] xi of every stored step, at the replay's rows
    env_state: EnvState
    sustain: sustain.SustainState  # p = 1: every step is new; kept for its episode_start flags
    noise: jax.Array  # [num_envs, action_dim] xi of each environment's previous step
    episode_return: jax.Array  # [num_envs] return of the running training episode
    env_steps: jax.Array  # [] int32, environment steps collected, summed over environments
    updates: jax.Array  # [] int32, gradient steps done
    key: jax.Array
    hyper: Hyper


# The per-environment fields of ACERAC's TrainState beyond those off_policy knows (off_policy.PER_ENV_FIELDS).
OWN_PER_ENV_FIELDS = ("noise_rows", "noise")


class Batch(NamedTuple):
    """A minibatch: the windows and the collecting actor's noises xi at their rows."""

    windows: replay.Windows
    noise: jax.Array  # [B, n, action_dim] xi of rows t .. t+n-1
    previous_noise: jax.Array  # [B, action_dim] xi of row t-1


@dataclasses.dataclass(frozen=True)
class Acerac:
    """The ACERAC functions for one environment and one static config (closures over the networks)."""

    env: VecEnv
    config: AceracConfig
    actor: MLP
    critic: ActionCritic
    optimizer: optax.GradientTransformation

    # ---- acting --------------------------------------------------------------------------------------------
    def mean_action(self, actor_params: Any, obs: jax.Array) -> jax.Array:
        """The evaluation policy: obs [..., obs_dim] -> mean action [..., action_dim]."""
        return self.actor.apply(actor_params, obs)

    def init(self, key: jax.Array, hyper: Hyper) -> TrainState:
        env_key, actor_key, critic_key, key = jax.random.split(key, 4)
        env_state = self.env.reset(env_key)
        num_envs, action_dim = self.env.num_envs, self.env.action_size
        actor_params = self.actor.init(actor_key, env_state.obs[:1])
        critic_params = self.critic.init(critic_key, env_state.obs[:1], jnp.zeros((1, action_dim)))
        buffer = off_policy.empty_replay(self.env, env_state, self.config.capacity_per_env)
        return TrainState(
            actor_params=actor_params,
            critic_params=critic_params,
            actor_opt_state=self.optimizer.init(actor_params),
            critic_opt_state=self.optimizer.init(critic_params),
            replay=buffer,
            noise_rows=self._keep_split(jnp.zeros((self.config.capacity_per_env, num_envs, action_dim)), buffer),
            env_state=env_state,
            sustain=sustain.init_sustain_state(num_envs, action_dim),
            noise=jnp.zeros((num_envs, action_dim)),
            episode_return=jnp.zeros((num_envs,)),
            env_steps=jnp.zeros((), jnp.int32),
            updates=jnp.zeros((), jnp.int32),
            key=key,
            hyper=hyper,
        )

    def _keep_split(self, rows: jax.Array, buffer: replay.ReplayState) -> jax.Array:
        """``rows`` ([capacity_per_env, num_envs, ...]) laid out as the replay buffer is (``parallel.keep_split``)."""
        return parallel.keep_split(self.env, buffer._replace(data=rows)).data

    def begin_episodes(self, state: TrainState, key: jax.Array) -> TrainState:
        """Fresh episodes on every training environment (off_policy.begin_episodes); the noise restarts with them
        (the sustain state's episode_start flags are set)."""
        return off_policy.begin_episodes(self.env, state, key)

    def collect_step(self, state: TrainState) -> tuple[TrainState, dict]:
        """One vector step: a = mu(s) + xi with each environment's AR(1) noise, env step, replay add; xi is written
        beside the buffer's row. The agent does not clip the action (the env does; docs/algorithm.md)."""
        key, eps_key = jax.random.split(state.key)
        hyper = state.hyper
        eps = jax.random.normal(eps_key, (self.env.num_envs, self.env.action_size))
        xi = ac.ar1_noise_step(state.noise, eps, state.sustain.episode_start, hyper.alpha, hyper.sigma)

        def policy(inputs, obs, noise):
            actor_params, sigma = inputs
            mean = self.mean_action(actor_params, obs)
            # Stored as Transition.log_prob, read by nothing in ACERAC: the noise's marginal density N(mu, sigma^2).
            return mean + noise, lambda action: gaussian_log_prob(action, mean, sigma)

        cursor = state.replay.cursor
        state, info = off_policy.collect_step(self.env, state._replace(key=key), policy,
                                              (state.actor_params, hyper.sigma), jnp.ones(()), 1, noise=xi)
        noise_rows = jax.lax.dynamic_update_index_in_dim(state.noise_rows, xi, cursor, 0)
        return state._replace(noise_rows=self._keep_split(noise_rows, state.replay), noise=xi), info

    # ---- learning ------------------------------------------------------------------------------------------
    def sample_minibatch(self, buffer: replay.ReplayState, key: jax.Array, batch_size: int) -> Batch:
        """``batch_size`` windows (``replay.sample_windows``) and their stored noises. ``buffer`` is the replay
        buffer with data (transitions, noise_rows), so that a split env splits both by environment."""
        transitions, noise_rows = buffer.data
        windows = replay.sample_windows(buffer._replace(data=transitions), key, batch_size, self.config.n)
        noise, previous_noise = replay.window_rows(noise_rows, windows.row, windows.env, self.config.n)
        return Batch(windows, noise, previous_noise)

    def gradients(self, state: TrainState, batch: Batch, key: jax.Array | None = None) -> tuple[Any, Any, dict]:
        """Actor and critic gradients of one minibatch (``acerac_gradients``); ``key`` is unused."""
        return acerac_gradients(self.actor.apply, self.critic.apply, state.actor_params, state.critic_params,
                                batch, state.hyper)

    def update(self, state: TrainState) -> tuple[TrainState, dict]:
        """One gradient evaluation, then an Adam step of the actor and one of the critic."""
        key, sample_key = jax.random.split(state.key)
        # The noise rows travel with the buffer (split by environment with it); the learner never sees them.
        with_rows = state._replace(replay=state.replay._replace(data=(state.replay.data, state.noise_rows)),
                                   **{field: None for field in OWN_PER_ENV_FIELDS})
        actor_grads, critic_grads, metrics = off_policy.minibatch_gradients(
            self.env, with_rows, self.config.batch_size, self.sample_minibatch, self.gradients, sample_key, sample_key
        )
        actor_params, actor_opt_state = off_policy.adam_step(
            self.optimizer, state.actor_params, state.actor_opt_state, actor_grads, state.hyper.actor_lr
        )
        critic_params, critic_opt_state = off_policy.adam_step(
            self.optimizer, state.critic_params, state.critic_opt_state, critic_grads, state.hyper.critic_lr
        )
        state = state._replace(
            actor_params=actor_params,
            critic_params=critic_params,
            actor_opt_state=actor_opt_state,
            critic_opt_state=critic_opt_state,
            updates=state.updates + 1,
            key=key,
        )
        return state, metrics

    # ---- the jitted chunk ----------------------------------------------------------------------------------
    def train_chunk(self, state: TrainState, num_cycles: int) -> tuple[TrainState, dict]:
        """``num_cycles`` cycles (``off_policy.train_chunk``)."""
        state, metrics = off_policy.train_chunk(state, num_cycles, self.collect_step, self.update, self.config)
        return state, {
            **metrics,
            "action_std": state.hyper.sigma,
            "params_finite": off_policy.all_finite((state.actor_params, state.critic_params)),
        }


def acerac_gradients(
    actor_apply: Callable,
    critic_apply: Callable,
    actor_params: Any,
    critic_params: Any,
    batch: Batch,
    hyper: Hyper,
) -> tuple[Any, Any, dict]:
    """Gradients of ACERAC's actor and critic losses on a minibatch of windows [B, n], from one backward pass.

    The actor loss (``autocorrelated.actor_loss``) reads the critic under stop-gradient, and the critic loss
    (``autocorrelated.window_critic_loss``) reads the actor only under stop-gradient (u_0 and the weighted TD d),
    so the gradient of their sum is the actor's gradient in the actor's parameters and the critic's in the critic's.
    The previous step's mean mu(s_{t-1}) carries no gradient, as in the released code.
    """
    windows = batch.windows
    data, previous, length, p = windows.data, windows.previous, windows.length, windows.p
    n = data.reward.shape[1]
    alpha, sigma = hyper.alpha, hyper.sigma
    actions = data.action
    bootstrap_obs = ac.last_valid(data.next_obs, length)  # s_{t+L}: the observation step t+L-1 reached
    terminal = ac.last_valid(data.terminated, length)
    means_old = actions - batch.noise  # mu_old(s_{t+k}) = a - xi
    previous_mean_old = previous.action - batch.previous_noise
    sg = jax.lax.stop_gradient

    def objective(actor_params, critic_params):
        obs = jnp.concatenate([data.obs, previous.obs[:, None], bootstrap_obs[:, None]], axis=1)  # [B, n + 2, obs]
        out = actor_apply(actor_params, obs)
        means, previous_mean, mean_after = out[:, :n], sg(out[:, n]), out[:, n + 1]
        log_rho = sg(ac.window_log_ratio(actions, means, means_old, previous.action, previous_mean,
                                         previous_mean_old, p, length, alpha, sigma))
        rho_bar = ac.truncated_window_weight(log_rho, hyper.b)
        u_first = sg(ac.critic_action_first(actions[:, 0], means[:, 0], previous.action, previous_mean, p, alpha))
        q_first = critic_apply(critic_params, data.obs[:, 0], u_first)
        u_after = ac.critic_action_bootstrap(mean_after, actions, means, length, alpha)
        q_after = critic_apply(sg(critic_params), bootstrap_obs, u_after)  # the actor's path into Q
        td = ac.window_td(q_first, data.reward, sg(q_after), terminal, length, hyper.gamma)
        d = ac.weighted_td(td, rho_bar)
        log_density = ac.window_log_density(actions, means, previous.action, previous_mean, p, length, alpha, sigma)
        bootstrap = ac.discounted_bootstrap(q_after, terminal, length, hyper.gamma)
        actor_loss = ac.actor_loss(log_density, d, length, means, bootstrap, rho_bar, hyper.bound_penalty)
        critic_loss = ac.window_critic_loss(q_first, d, length)
        metrics = {
            "actor_loss": actor_loss,
            "critic_loss": critic_loss,
            "mean_weight": jnp.mean(rho_bar),
            "truncated_fraction": jnp.mean(log_rho > jnp.log(hyper.b)),
            "mean_abs_d": jnp.mean(jnp.abs(d)),
            "mean_abs_td": jnp.mean(jnp.abs(td)),
            "mean_value": jnp.mean(q_first),
            "mean_length": jnp.mean(length.astype(jnp.float32)),
            "previous_fraction": jnp.mean(p.astype(jnp.float32)),
        }
        return actor_loss + critic_loss, metrics

    (actor_grads, critic_grads), metrics = jax.grad(objective, argnums=(0, 1), has_aux=True)(
        actor_params, critic_params
    )
    return actor_grads, critic_grads, metrics


def make_acerac(env: VecEnv, config: AceracConfig) -> Acerac:
    return Acerac(
        env=env,
        config=config,
        actor=MLP(config.hidden_sizes, env.action_size, config.activation),  # normc kernels, zero biases
        critic=ActionCritic(config.hidden_sizes, config.activation),
        optimizer=optax.scale_by_adam(b1=0.9, b2=0.999, eps=config.adam_eps),
    )


def plan_acerac(cfg: Any, num_envs: int) -> tuple[AceracConfig, Hyper]:
    """The static AceracConfig and the swept Hyper of algo=acerac, every field checked (ConfigError)."""
    n = number(cfg, "algo.n", integer=True, low=1)
    replay_plan = plan_replay(cfg, num_envs, window=n)
    hidden_sizes, activation = plan_networks(cfg)
    alpha = number(cfg, "algo.alpha", low=0)
    if alpha >= 1:
        raise ConfigError(f"algo.alpha={alpha!r} must be < 1 (the noise's lag-1 autocorrelation, in [0, 1))")
    hyper = make_hyper(
        alpha=alpha,
        sigma=number(cfg, "algo.sigma", low=0, low_open=True),
        actor_lr=number(cfg, "algo.actor_lr", low=0, low_open=True),
        critic_lr=number(cfg, "algo.critic_lr", low=0, low_open=True),
        b=number(cfg, "algo.b", low=0, low_open=True),
        gamma=number(cfg, "algo.gamma", low=0, low_open=True, high=1),
        bound_penalty=number(cfg, "algo.bound_penalty", low=0),
    )
    config = AceracConfig(
        n=n,
        hidden_sizes=hidden_sizes,
        activation=activation,
        **replay_plan._asdict(),
        adam_eps=number(cfg, "algo.adam_eps", low=0, low_open=True),
    )
    return config, hyper
