"""SAC and SusSAC (SAC whose behaviour policy sustains actions) as pure functions over one TrainState pytree.

SAC: twin Q critics with Polyak-averaged targets, a tanh-squashed Gaussian actor, an automatically tuned entropy
temperature alpha (target entropy -action_dim), rewards scaled by ``reward_scale`` in the critic target.
SusSAC: the same learner; only the behaviour policy differs: at every environment step it keeps the action it holds
with probability 1 - p_t (p_t = 1 / E_t, the SusACER schedule E_0, T_E) and takes a fresh tanh-Gaussian draw
otherwise, at episode starts and after ``hold_limit`` steps (``off_policy.collect_step``, shared with SusACER).
Plain SAC is SusSAC with E_0 = 1 (p = 1: a fresh draw every step), one code path as ACER is SusACER with E_0 = 1;
the only cost is one uniform draw per environment step. SAC learns from single transitions (no importance weights),
so sustained data needs no correction: Q(s, a) is learnt for whatever action was executed at s. Evaluation acts
every step with the mean action tanh(mu(s)).

Coloured exploration noise (``algo.noise_beta`` > 0; Eberhard et al., "Pink Noise Is All You Need", ICLR 2023): the
standard normals of the tanh-Gaussian draw tanh(mu + sigma * eps) come from a per-environment 1/f**beta process
(``core/coloured_noise.py``; 1 pink, 2 red) kept in ``ColouredTrainState.exploration``, with a fresh sequence of T =
``noise_length`` steps (default: the env's episode length in env steps) at every episode start. Each step's noise
is still (about) a standard normal, so the losses are unchanged: SAC needs no correction for it, as for sustained
actions. SusSAC's sustain decision is unchanged (a candidate is drawn every step; holding replaces it). With
noise_beta = 0 (the default) the state is the plain TrainState and the white path exactly the one without the option.
"""

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

from envs import EnvState, VecEnv
from susacer_jax.algos import off_policy
from susacer_jax.algos.common import swept_arrays
from susacer_jax.config import ConfigError, choice, number, plan_networks, plan_replay, plan_schedule, value_at
from susacer_jax.core import coloured_noise, hold_schedules, replay, sac_losses, sustain
from susacer_jax.core.distributions import tanh_gaussian, tanh_gaussian_sample
from susacer_jax.core.networks import GaussianActor, TwinQ
from susacer_jax.time_scale import time_scale_of


@dataclasses.dataclass(frozen=True)
class SacConfig:
    """Static settings: they fix array shapes or the program's structure, so changing one recompiles."""

    batch_size: int = 256
    hidden_sizes: tuple[int, ...] = (256, 256)
    activation: str = "relu"
    capacity_per_env: int = 1_000_000
    learning_starts: int = 10_000  # environment steps, summed over environments
    updates_per_cycle: int = 1
    vector_steps_per_cycle: int = 1
    hold_limit: int = 4  # SusSAC's L_max: a held action is replaced after this many steps (SusACER: n)
    init_alpha: float = 1.0
    target_entropy: float | None = None  # None: -action_dim (Haarnoja et al.); Brax's SAC uses -action_dim / 2
    adam_eps: float = 1e-8
    # Coloured exploration noise (module docstring). noise_beta: the spectrum's exponent, 0 white (the plain path, no
    # state), 1 pink, 2 red; static, it fixes the noise's amplitudes. noise_length: T, steps per sequence (None: the
    # env's episode length, env.episode_length); noise_fmin: the low-frequency cutoff (0: 1 / T). Both are left at
    # these defaults when noise_beta is 0, so a white run's static config does not depend on them.
    noise_beta: float = 0.0
    noise_length: int | None = None
    noise_fmin: float = 0.0
    schedule_clock: str = "total"  # what t of E_t counts (core/hold_schedules.py): all envs' steps, per env, updates


class Hyper(NamedTuple):
    """Numbers a sweep varies, each a float32 array ([] for one run, [sweep] under vmap)."""

    e0: jax.Array
    te: jax.Array
    actor_lr: jax.Array
    critic_lr: jax.Array
    alpha_lr: jax.Array
    tau: jax.Array
    gamma: jax.Array
    reward_scale: jax.Array


def make_hyper(**values: float) -> Hyper:
    return swept_arrays(Hyper, **values)


class TrainState(NamedTuple):
    """Everything a run needs to continue."""

    actor_params: Any
    critic_params: Any  # twin Q
    target_critic_params: Any
    log_alpha: jax.Array  # [] log of the entropy temperature
    actor_opt_state: Any
    critic_opt_state: Any
    alpha_opt_state: Any
    replay: replay.ReplayState
    env_state: EnvState
    sustain: sustain.SustainState
    episode_return: jax.Array  # [num_envs] return of the running training episode
    env_steps: jax.Array  # [] int32, environment steps collected, summed over environments
    updates: jax.Array  # [] int32, gradient steps done
    key: jax.Array
    hyper: Hyper


# The train state of a run with coloured noise (noise_beta > 0): TrainState's fields, then ``exploration``, every
# environment's coloured-noise process ([num_envs, T, action_dim] sequences, coloured_noise.ColouredNoiseState). A
# white run keeps TrainState itself, with no such field, not even a None one: orbax restores a checkpoint only into
# the tree it saved, so a field added to TrainState would stop every SAC checkpoint written before it from resuming.
ColouredTrainState = NamedTuple(  # noqa: UP014  (TrainState's fields, not repeated by hand)
    "ColouredTrainState",
    [*TrainState.__annotations__.items(), ("exploration", coloured_noise.ColouredNoiseState)],
)


def exploration_of(state: Any) -> coloured_noise.ColouredNoiseState | None:
    """A train state's coloured-noise process; None for a white run (a TrainState)."""
    return getattr(state, "exploration", None)


@dataclasses.dataclass(frozen=True)
class Sac:
    """The SAC / SusSAC functions for one environment and one static config (closures over the networks)."""

    env: VecEnv
    config: SacConfig
    actor: GaussianActor
    critic: TwinQ
    optimizer: optax.GradientTransformation

    @property
    def target_entropy(self) -> float:
        if self.config.target_entropy is not None:
            return self.config.target_entropy
        return -float(self.env.action_size)

    @property
    def coloured(self) -> bool:
        """Whether the behaviour policy explores with coloured noise (noise_beta > 0; static)."""
        return self.config.noise_beta > 0

    @property
    def noise_length(self) -> int:
        """T of the coloured noise: ``noise_length``, or the env's episode length in its own (env) steps."""
        return self.config.noise_length if self.config.noise_length is not None else int(self.env.episode_length)

    def new_action_probability(self, state: Any) -> jax.Array:
        """p_t of the sustain schedule at the state's clock time (``algo.schedule_clock``)."""
        t = hold_schedules.clock_time(self.config.schedule_clock, state.env_steps, state.updates, self.env.num_envs)
        return sustain.new_action_probability(t, state.hyper.e0, state.hyper.te)

    def mean_action(self, actor_params: Any, obs: jax.Array) -> jax.Array:
        """The evaluation policy: obs [..., obs_dim] -> tanh(mu(obs)) [..., action_dim]."""
        mean, _ = self.actor.apply(actor_params, obs)
        return jnp.tanh(mean)

    def init(self, key: jax.Array, hyper: Hyper) -> TrainState | Any:
        """A fresh train state: a TrainState, or with coloured noise a ColouredTrainState."""
        env_key, actor_key, critic_key, key = jax.random.split(key, 4)
        env_state = self.env.reset(env_key)
        num_envs, action_dim = self.env.num_envs, self.env.action_size
        actor_params = self.actor.init(actor_key, env_state.obs[:1])
        critic_params = self.critic.init(critic_key, env_state.obs[:1], jnp.zeros((1, action_dim)))
        log_alpha = jnp.log(jnp.asarray(self.config.init_alpha, jnp.float32))
        if self.coloured:  # a key of its own, split off only here: the white path's keys stay as they were
            key, noise_key = jax.random.split(key)
        state = TrainState(
            actor_params=actor_params,
            critic_params=critic_params,
            target_critic_params=critic_params,
            log_alpha=log_alpha,
            actor_opt_state=self.optimizer.init(actor_params),
            critic_opt_state=self.optimizer.init(critic_params),
            alpha_opt_state=self.optimizer.init(log_alpha),
            replay=off_policy.empty_replay(self.env, env_state, self.config.capacity_per_env),
            env_state=env_state,
            sustain=sustain.init_sustain_state(num_envs, action_dim),
            episode_return=jnp.zeros((num_envs,)),
            env_steps=jnp.zeros((), jnp.int32),
            updates=jnp.zeros((), jnp.int32),
            key=key,
            hyper=hyper,
        )
        if not self.coloured:
            return state
        exploration = coloured_noise.init(noise_key, num_envs, action_dim, self.noise_length, self.config.noise_beta,
                                          self.config.noise_fmin)
        return ColouredTrainState(*state, exploration=exploration)

    def begin_episodes(self, state: TrainState, key: jax.Array) -> TrainState:
        """Fresh episodes on every training environment (off_policy.begin_episodes). The coloured noise needs
        nothing here: the sustain state's episode starts give each environment a fresh sequence at its next step."""
        return off_policy.begin_episodes(self.env, state, key)

    def collect_step(self, state: TrainState) -> tuple[TrainState, dict]:
        """One vector step: a tanh-Gaussian draw, sustained with probability 1 - p_t; env step; replay add.

        With coloured noise, the draw's standard normals are the next step of each environment's coloured sequence
        (a fresh one where ``state.sustain.episode_start``), advanced here on all environments with a key split off
        the state's; ``off_policy.collect_step`` then hands each device of a split env its rows of it, as it does
        with white noise. White noise (noise_beta = 0): drawn inside ``off_policy.collect_step``, no extra split.
        """

        def policy(actor_params, obs, noise):
            mean, log_std = self.actor.apply(actor_params, obs)
            candidate, _ = tanh_gaussian(noise, mean, log_std)
            # SAC's losses never read behaviour log-densities (no importance weights): the stored field is 0.
            return candidate, lambda action: jnp.zeros(action.shape[:-1])

        p = self.new_action_probability(state)
        if not self.coloured:
            return off_policy.collect_step(self.env, state, policy, state.actor_params, p, self.config.hold_limit)
        key, noise_key = jax.random.split(state.key)
        exploration, noise = coloured_noise.next(state.exploration, noise_key, state.sustain.episode_start)
        state = state._replace(key=key, exploration=exploration)
        return off_policy.collect_step(self.env, state, policy, state.actor_params, p, self.config.hold_limit,
                                       noise=noise)

    def sample_minibatch(self, buffer: replay.ReplayState, key: jax.Array, batch_size: int) -> replay.Transition:
        """``batch_size`` single transitions drawn uniformly over the stored steps (``replay.sample_transitions``)."""
        return replay.sample_transitions(buffer, key, batch_size)

    def gradients(self, state: TrainState, batch: replay.Transition, key: jax.Array) -> tuple[Any, Any, Any, dict]:
        """Critic, actor and temperature gradients on a minibatch of B transitions, all at the current parameters."""
        hyper = state.hyper
        alpha = jnp.exp(state.log_alpha)
        next_key, now_key = jax.random.split(key)
        next_mean, next_log_std = self.actor.apply(state.actor_params, batch.next_obs)
        next_action, next_log_prob = tanh_gaussian_sample(next_key, next_mean, next_log_std)
        next_q = self.critic.apply(state.target_critic_params, batch.next_obs, next_action)
        target = sac_losses.soft_q_target(
            batch.reward, batch.terminated, next_q, next_log_prob, alpha, hyper.gamma, hyper.reward_scale
        )

        def critic_objective(params):
            q = self.critic.apply(params, batch.obs, batch.action)
            return sac_losses.critic_loss(q, target), q

        def actor_objective(params):
            mean, log_std = self.actor.apply(params, batch.obs)
            action, log_prob = tanh_gaussian_sample(now_key, mean, log_std)
            q = self.critic.apply(state.critic_params, batch.obs, action)
            return sac_losses.actor_loss(log_prob, q, alpha), log_prob

        (critic_loss, q), critic_grads = jax.value_and_grad(critic_objective, has_aux=True)(state.critic_params)
        (actor_loss, log_prob), actor_grads = jax.value_and_grad(actor_objective, has_aux=True)(state.actor_params)
        alpha_loss, alpha_grad = jax.value_and_grad(sac_losses.temperature_loss)(
            state.log_alpha, log_prob, self.target_entropy
        )
        metrics = {
            "critic_loss": critic_loss,
            "actor_loss": actor_loss,
            "alpha_loss": alpha_loss,
            "alpha": alpha,
            "entropy": -jnp.mean(log_prob),
            "mean_q": jnp.mean(q),
        }
        return critic_grads, actor_grads, alpha_grad, metrics

    def update(self, state: TrainState) -> tuple[TrainState, dict]:
        """One gradient step of critics, actor and temperature (Adam), then the Polyak step of the targets."""
        key, sample_key, noise_key = jax.random.split(state.key, 3)
        critic_grads, actor_grads, alpha_grad, metrics = off_policy.minibatch_gradients(
            self.env, state._replace(exploration=None) if self.coloured else state,  # no gradient step reads it
            self.config.batch_size, self.sample_minibatch, self.gradients, sample_key, noise_key
        )
        hyper = state.hyper
        critic_params, critic_opt_state = off_policy.adam_step(
            self.optimizer, state.critic_params, state.critic_opt_state, critic_grads, hyper.critic_lr
        )
        actor_params, actor_opt_state = off_policy.adam_step(
            self.optimizer, state.actor_params, state.actor_opt_state, actor_grads, hyper.actor_lr
        )
        log_alpha, alpha_opt_state = off_policy.adam_step(
            self.optimizer, state.log_alpha, state.alpha_opt_state, alpha_grad, hyper.alpha_lr
        )
        state = state._replace(
            actor_params=actor_params,
            critic_params=critic_params,
            target_critic_params=sac_losses.polyak(state.target_critic_params, critic_params, hyper.tau),
            log_alpha=log_alpha,
            actor_opt_state=actor_opt_state,
            critic_opt_state=critic_opt_state,
            alpha_opt_state=alpha_opt_state,
            updates=state.updates + 1,
            key=key,
        )
        return state, metrics

    def train_chunk(self, state: TrainState, num_cycles: int) -> tuple[TrainState, dict]:
        """``num_cycles`` cycles (``off_policy.train_chunk``), plus the sustain schedule at the chunk's end."""
        state, metrics = off_policy.train_chunk(state, num_cycles, self.collect_step, self.update, self.config)
        p = self.new_action_probability(state)
        return state, {
            **metrics,
            "expected_hold": 1.0 / p,
            "p": p,
            "params_finite": off_policy.all_finite(
                (state.actor_params, state.critic_params, state.target_critic_params, state.log_alpha)
            ),
        }


def make_sac(env: VecEnv, config: SacConfig) -> Sac:
    return Sac(
        env=env,
        config=config,
        actor=GaussianActor(config.hidden_sizes, env.action_size, config.activation),
        critic=TwinQ(config.hidden_sizes, config.activation),
        optimizer=optax.scale_by_adam(b1=0.9, b2=0.999, eps=config.adam_eps),
    )


def plan_sac(cfg: Any, num_envs: int) -> tuple[SacConfig, Hyper]:
    """The static SacConfig and the swept Hyper of algo=sussac / algo=sac, every field checked (ConfigError)."""
    replay_plan = plan_replay(cfg, num_envs, window=1)
    hidden_sizes, activation = plan_networks(cfg)
    e0, te = plan_schedule(cfg, plain=value_at(cfg, "algo.name") == "sac")
    hyper = make_hyper(
        e0=e0,
        te=te,
        actor_lr=number(cfg, "algo.actor_lr", low=0, low_open=True),
        critic_lr=number(cfg, "algo.critic_lr", low=0, low_open=True),
        alpha_lr=number(cfg, "algo.alpha_lr", low=0, low_open=True),
        tau=number(cfg, "algo.tau", low=0, low_open=True, high=1),
        gamma=number(cfg, "algo.gamma", low=0, low_open=True, high=1),
        reward_scale=number(cfg, "algo.reward_scale", low=0, low_open=True),
    )
    hold_limit = number(cfg, "algo.hold_limit", integer=True, low=1)
    init_alpha = number(cfg, "algo.init_alpha", low=0, low_open=True)
    target_entropy = None if value_at(cfg, "algo.target_entropy") is None else number(cfg, "algo.target_entropy")
    noise = plan_noise(cfg)
    config = SacConfig(
        hidden_sizes=hidden_sizes,
        activation=activation,
        **replay_plan._asdict(),
        hold_limit=hold_limit,
        init_alpha=init_alpha,
        target_entropy=target_entropy,
        adam_eps=number(cfg, "algo.adam_eps", low=0, low_open=True),
        **noise,
        # A run folder from before the setting existed counted all environments' steps.
        schedule_clock=choice(cfg, "algo.schedule_clock", hold_schedules.CLOCKS, missing="total"),
    )
    return config, hyper


def plan_noise(cfg: Any) -> dict[str, Any]:
    """algo.noise_beta, algo.noise_length and algo.noise_fmin checked (ConfigError naming the field), as SacConfig's
    fields; each defaults where the config lacks it (a run folder from before them: white noise).

    noise_length null is the episode length the env really has, in its env steps: env.episode_length counts control
    steps of the env's own, and at env.time_scale=k the env's episodes are k times as many steps (``envs.make``),
    so T = k x env.episode_length and a sequence still spans one episode. An explicit noise_length counts env steps
    at the run's control step and is not scaled with k. All three are checked also with white noise, whose static
    config keeps their defaults."""
    beta = number(cfg, "algo.noise_beta", low=0, missing=0.0)
    fmin = number(cfg, "algo.noise_fmin", low=0, high=0.5, missing=0.0)
    given = value_at(cfg, "algo.noise_length") if "noise_length" in cfg.algo else None
    if given is not None:
        length = number(cfg, "algo.noise_length", integer=True, low=2)
    else:
        episode = number(cfg, "env.episode_length", integer=True, low=1)
        length = episode * time_scale_of(cfg)
        if length < 2:
            raise ConfigError(f"algo.noise_length=null takes the episode length, {length} env steps, and coloured "
                              "noise needs sequences of >= 2 steps: set algo.noise_length")
    if beta == 0:
        return {}
    return {"noise_beta": beta, "noise_length": length, "noise_fmin": fmin}
