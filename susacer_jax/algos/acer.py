"""SusACER (and ACER, which is SusACER with E_0 = 1) as pure functions over one TrainState pytree.

The jitted training chunk is ``lax.scan`` over cycles; a cycle collects ``vector_steps_per_cycle`` vector steps
(act with the sustain process, step every environment, add to replay) and then, once learning has started, does
``updates_per_cycle`` gradient steps. Numbers that a sweep varies live in ``TrainState.hyper`` as arrays, so
``jax.vmap`` over a leading axis of TrainState runs a grid of runs as one program; shapes live in AcerConfig.

With ``normalize_obs`` the actor and critic see observations standardised by running statistics of every
observation collected so far; the statistics travel with the actor (``NormalizedActor``), so the evaluation policy
uses them too. The replay buffer keeps raw observations, and a minibatch is standardised with the statistics of the
moment it is drawn (as Brax's SAC does), so old and new data pass through the same input layer.
"""

import dataclasses
import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

from envs import EnvState, VecEnv
from susacer_jax.algos import off_policy
from susacer_jax.algos.common import linear_decay, swept_arrays
from susacer_jax.config import (
    ConfigError,
    choice,
    flag,
    number,
    plan_lr_decay,
    plan_networks,
    plan_replay,
    plan_schedule,
    value_at,
)
from susacer_jax.core import hold_schedules, losses, normalization, replay, sustain
from susacer_jax.core.distributions import gaussian_log_prob
from susacer_jax.core.networks import MLP, Critic, Scaled, normc_init


@dataclasses.dataclass(frozen=True)
class AcerConfig:
    """Static settings: they fix array shapes or the program's structure, so changing one recompiles."""

    n: int = 4  # trajectory length, also the hold limit L_max
    batch_size: int = 256
    hidden_sizes: tuple[int, ...] = (256, 256)
    activation: str = "tanh"
    capacity_per_env: int = 1_000_000
    learning_starts: int = 10_000  # environment steps, summed over environments
    updates_per_cycle: int = 1
    vector_steps_per_cycle: int = 1
    adam_eps: float = 1e-7  # the released code's Keras Adam default
    scale_std: bool = True  # sigma_0 / sqrt(min(E, L_max)) as the paper; False keeps sigma_0 (the released code)
    normalize_obs: bool = False  # standardise the networks' inputs by running statistics (not in the paper)
    actor_output_scale: float = 1.0  # the actor's output kernel is normc times this (1: the released code)
    lr_decay_cycles: int = 0  # R of algo.lr_schedule=linear (common.linear_decay); 0 keeps the step sizes constant
    # Which expected hold each environment acts with (core/hold_schedules.py): linear (E_t for all), population
    # (environment i holds arm i mod K) or bandit; the target policy keeps the linear schedule's E_t in every case.
    schedule: str = "linear"
    schedule_clock: str = "total"  # what t of E_t counts: env steps over all envs, env steps per env, or updates
    arms: tuple[float, ...] = ()  # the arms' initial expected hold lengths (population, bandit)
    arms_te: float = 0.0  # clock time over which every arm falls to 1; 0: the arms keep their E
    bandit_window: int = 16  # finished episodes per arm that the bandit remembers
    bandit_floor: float = 0.1  # probability that a starting episode's arm is drawn uniformly


class Hyper(NamedTuple):
    """Numbers a sweep varies, each a float32 array ([] for one run, [sweep] under vmap)."""

    e0: jax.Array
    te: jax.Array
    actor_lr: jax.Array
    critic_lr: jax.Array
    b: jax.Array
    sigma0: jax.Array
    gamma: jax.Array
    bound_penalty: jax.Array


def make_hyper(**values: float) -> Hyper:
    return swept_arrays(Hyper, **values)


class NormalizedActor(NamedTuple):
    """The actor of a run with ``normalize_obs``: its network's parameters and the observation statistics that
    both networks standardise their inputs with. Without ``normalize_obs`` the actor is the network's parameters
    alone (the train state, and so every checkpoint, is then as it was before the option existed)."""

    net: Any
    obs_stats: normalization.RunningStats


class TrainState(NamedTuple):
    """Everything a run needs to continue."""

    actor_params: Any  # the actor network's parameters, or a NormalizedActor (AcerConfig.normalize_obs)
    critic_params: Any
    actor_opt_state: Any
    critic_opt_state: Any
    replay: replay.ReplayState
    env_state: EnvState
    sustain: sustain.SustainState
    episode_return: jax.Array  # [num_envs] return of the running training episode
    env_steps: jax.Array  # [] int32, environment steps collected, summed over environments
    updates: jax.Array  # [] int32, gradient steps done
    key: jax.Array
    hyper: Hyper


# The train state of a run with algo.schedule=bandit: TrainState's fields, then ``bandit``, the bandit's arms and
# evidence (hold_schedules.BanditState). A separate type, so that every other run's state (and checkpoint) is a
# TrainState as before.
BanditTrainState = NamedTuple(  # noqa: UP014  (TrainState's fields, not repeated by hand)
    "BanditTrainState",
    [*TrainState.__annotations__.items(), ("bandit", hold_schedules.BanditState)],
)


class Schedule(NamedTuple):
    """The sustain schedule at one moment: expected hold E_t [], new-action probability p_t [], action std []."""

    expected_hold: jax.Array
    p: jax.Array
    std: jax.Array


@dataclasses.dataclass(frozen=True)
class Acer:
    """The SusACER functions for one environment and one static config (closures over the networks)."""

    env: VecEnv
    config: AcerConfig
    actor: MLP
    critic: Critic
    optimizer: optax.GradientTransformation

    # ---- schedule and acting -------------------------------------------------------------------------------
    def clock(self, state: Any) -> jax.Array:
        """The schedule's time t [] (``algo.schedule_clock``): env steps over all envs, per env, or updates."""
        return hold_schedules.clock_time(self.config.schedule_clock, state.env_steps, state.updates,
                                         self.env.num_envs)

    def schedule(self, t: jax.Array, hyper: Hyper) -> Schedule:
        """The target policy's schedule at clock time t (the linear one, whatever ``algo.schedule``)."""
        expected_hold = sustain.expected_hold_length(t, hyper.e0, hyper.te)
        std = (
            sustain.action_std(expected_hold, hyper.sigma0, self.config.n)
            if self.config.scale_std
            else hyper.sigma0
        )
        return Schedule(expected_hold=expected_hold, p=1.0 / expected_hold, std=std)

    def mean_action(self, actor_params: Any, obs: jax.Array) -> jax.Array:
        """The evaluation policy: obs [..., obs_dim] -> mean action [..., action_dim]."""
        actor_apply, _ = self.networks(actor_params)
        return actor_apply(self.actor_net(actor_params), obs)

    def networks(self, actor_params: Any) -> tuple[Callable, Callable]:
        """(actor_apply, critic_apply): the two networks as functions of (their parameters, raw obs
        [..., obs_dim]), standardising the observations first where ``normalize_obs``."""
        if not self.config.normalize_obs:
            return self.actor.apply, self.critic.apply
        standardise = functools.partial(normalization.normalize, actor_params.obs_stats)
        return (lambda params, obs: self.actor.apply(params, standardise(obs)),
                lambda params, obs: self.critic.apply(params, standardise(obs)))

    def actor_net(self, actor_params: Any) -> Any:
        """The actor network's parameters (what its optimiser updates)."""
        return actor_params.net if self.config.normalize_obs else actor_params

    def _with_net(self, actor_params: Any, net: Any) -> Any:
        return actor_params._replace(net=net) if self.config.normalize_obs else net

    def arm_holds(self, t: jax.Array) -> jax.Array:
        """The arms' expected hold lengths at clock time t: [K] (population, bandit)."""
        return hold_schedules.arm_holds(jnp.asarray(self.config.arms, jnp.float32), t, self.config.arms_te)

    def env_arms(self, state: Any) -> jax.Array:
        """Each environment's arm: [num_envs] int32 (population: i mod K; bandit: the bandit's)."""
        if self.config.schedule == "bandit":
            return state.bandit.arm
        return hold_schedules.population_arms(self.env.num_envs, len(self.config.arms))

    def init(self, key: jax.Array, hyper: Hyper) -> TrainState:
        env_key, actor_key, critic_key, key = jax.random.split(key, 4)
        env_state = self.env.reset(env_key)
        # The statistics start at mean 0, variance 1: the networks' first inputs are the raw observations.
        net = self.actor.init(actor_key, env_state.obs[:1])
        critic_params = self.critic.init(critic_key, env_state.obs[:1])
        actor_params = NormalizedActor(net, normalization.init_stats(self.env.obs_size)) if (
            self.config.normalize_obs) else net
        num_envs, action_dim = self.env.num_envs, self.env.action_size
        state = TrainState(
            actor_params=actor_params,
            critic_params=critic_params,
            actor_opt_state=self.optimizer.init(net),
            critic_opt_state=self.optimizer.init(critic_params),
            replay=off_policy.empty_replay(self.env, env_state, self.config.capacity_per_env),
            env_state=env_state,
            sustain=sustain.init_sustain_state(num_envs, action_dim),
            episode_return=jnp.zeros((num_envs,)),
            env_steps=jnp.zeros((), jnp.int32),
            updates=jnp.zeros((), jnp.int32),
            key=key,
            hyper=hyper,
        )
        if self.config.schedule != "bandit":
            return state
        return BanditTrainState(*state, bandit=hold_schedules.bandit_init(
            num_envs, len(self.config.arms), self.config.bandit_window))

    def begin_episodes(self, state: TrainState, key: jax.Array) -> TrainState:
        """Fresh episodes on every training environment (off_policy.begin_episodes)."""
        return off_policy.begin_episodes(self.env, state, key)

    def collect_step(self, state: TrainState) -> tuple[TrainState, dict]:
        """One vector step: the Gaussian behaviour policy with the sustain process, env step, replay add.

        Under ``schedule=linear`` every environment acts with the target's p_t; under population and bandit each
        with its arm's (at the target's action std, core/hold_schedules.py). The bandit gives every environment that
        starts an episode its arm first, and records the episodes the step ends."""
        t = self.clock(state)
        schedule = self.schedule(t, state.hyper)
        p = schedule.p
        if self.config.schedule == "bandit":
            key, assign_key = jax.random.split(state.key)
            bandit = hold_schedules.bandit_assign(state.bandit, assign_key, state.sustain.episode_start,
                                                  self.config.bandit_floor)
            state = state._replace(key=key, bandit=bandit)
        if self.config.schedule != "linear":
            p = 1.0 / self.arm_holds(t)[self.env_arms(state)]
        if self.config.normalize_obs:
            # The statistics count the observation about to be acted on, so the first step is already standardised.
            stats = normalization.update_stats(state.actor_params.obs_stats, state.env_state.obs)
            state = state._replace(actor_params=state.actor_params._replace(obs_stats=stats))

        def policy(inputs, obs, noise):
            actor_params, std = inputs
            mean = self.mean_action(actor_params, obs)
            return mean + std * noise, lambda action: gaussian_log_prob(action, mean, std)

        state, info = off_policy.collect_step(self.env, state, policy, (state.actor_params, schedule.std), p,
                                              self.config.n)
        if self.config.schedule == "bandit":
            state = state._replace(bandit=hold_schedules.bandit_record(state.bandit, info["ended"],
                                                                       info["finished_return"]))
        return state, info

    # ---- learning ------------------------------------------------------------------------------------------
    def sample_minibatch(self, buffer: replay.ReplayState, key: jax.Array, batch_size: int) -> replay.Trajectories:
        """``batch_size`` n-step trajectories starting at uniformly drawn agent steps (``replay.sample``)."""
        return replay.sample(buffer, key, batch_size, self.config.n)

    def gradients(self, state: TrainState, batch: replay.Trajectories, key: jax.Array | None = None
                  ) -> tuple[Any, Any, dict]:
        """Actor and critic gradients of one minibatch (see ``acer_gradients``). ``key`` is unused (SusACER's
        gradients draw no noise); it is there so SAC's and SusACER's gradients share one signature. The actor's
        gradients are those of its network's parameters (the observation statistics are not learned)."""
        actor_apply, critic_apply = self.networks(state.actor_params)
        return acer_gradients(
            actor_apply,
            critic_apply,
            self.actor_net(state.actor_params),
            state.critic_params,
            batch,
            self.schedule(self.clock(state), state.hyper),
            state.hyper,
        )

    def update(self, state: TrainState) -> tuple[TrainState, dict]:
        """One gradient step of actor and critic on a fresh minibatch, with Adam."""
        key, sample_key = jax.random.split(state.key)
        actor_grads, critic_grads, metrics = off_policy.minibatch_gradients(
            self.env, state, self.config.batch_size, self.sample_minibatch, self.gradients, sample_key, sample_key
        )
        actor_lr, critic_lr = self.step_sizes(state)
        net, actor_opt_state = self._adam_step(
            self.actor_net(state.actor_params), state.actor_opt_state, actor_grads, actor_lr
        )
        critic_params, critic_opt_state = self._adam_step(
            state.critic_params, state.critic_opt_state, critic_grads, critic_lr
        )
        state = state._replace(
            actor_params=self._with_net(state.actor_params, net),
            critic_params=critic_params,
            actor_opt_state=actor_opt_state,
            critic_opt_state=critic_opt_state,
            updates=state.updates + 1,
            key=key,
        )
        return state, metrics

    def step_sizes(self, state: TrainState) -> tuple[jax.Array, jax.Array]:
        """(actor, critic) step sizes of the current cycle's updates: the swept ones, both times ``linear_decay``
        under ``algo.lr_schedule=linear`` (over the cycles of total_timesteps)."""
        actor_lr, critic_lr = state.hyper.actor_lr, state.hyper.critic_lr
        if not self.config.lr_decay_cycles:
            return actor_lr, critic_lr
        # A cycle collects its vector steps before its updates, so env_steps already counts the current cycle.
        cycles_done = state.env_steps // (self.env.num_envs * self.config.vector_steps_per_cycle) - 1
        decay = linear_decay(cycles_done, self.config.lr_decay_cycles)
        return actor_lr * decay, critic_lr * decay

    def arm_metrics(self, state: Any) -> dict[str, jax.Array]:
        """Per arm (named by its initial E): its share of the environments and its expected hold now; under the
        bandit also its posterior mean signal. And the behaviour's expected hold, averaged over environments."""
        holds = self.arm_holds(self.clock(state))
        arm = self.env_arms(state)
        counts = hold_schedules.shares(arm, len(self.config.arms))
        names = [arm_name(e) for e in self.config.arms]
        metrics = {"behaviour_hold": jnp.mean(holds[arm])}
        metrics |= {f"share_{name}": counts[i] / self.env.num_envs for i, name in enumerate(names)}
        metrics |= {f"hold_{name}": holds[i] for i, name in enumerate(names)}
        if self.config.schedule == "bandit":
            mean, _ = hold_schedules.arm_posteriors(state.bandit)
            metrics |= {f"signal_{name}": mean[i] for i, name in enumerate(names)}
        return metrics

    def _adam_step(self, params, opt_state, grads, learning_rate):
        return off_policy.adam_step(self.optimizer, params, opt_state, grads, learning_rate)

    # ---- the jitted chunk ----------------------------------------------------------------------------------
    def train_chunk(self, state: TrainState, num_cycles: int) -> tuple[TrainState, dict]:
        """``num_cycles`` cycles (``off_policy.train_chunk``), plus the schedule at the chunk's end."""
        state, metrics = off_policy.train_chunk(state, num_cycles, self.collect_step, self.update, self.config)
        schedule = self.schedule(self.clock(state), state.hyper)
        if self.config.lr_decay_cycles:  # a constant run's metrics.csv keeps its columns
            metrics = {**metrics, **dict(zip(("actor_lr", "critic_lr"), self.step_sizes(state), strict=True))}
        if self.config.schedule != "linear":  # a linear run's metrics.csv keeps its columns
            metrics = {**metrics, **self.arm_metrics(state)}
        return state, {
            **metrics,
            "expected_hold": schedule.expected_hold,
            "p": schedule.p,
            "action_std": jnp.mean(schedule.std),
            "params_finite": off_policy.all_finite((state.actor_params, state.critic_params)),
        }


def acer_gradients(
    actor_apply: Callable,
    critic_apply: Callable,
    actor_params: Any,
    critic_params: Any,
    batch: replay.Trajectories,
    schedule: Schedule,
    hyper: Hyper,
) -> tuple[Any, Any, dict]:
    """Gradients of the SusACER actor and critic losses on a minibatch [B, n].

    Only s_0 and a_0 carry gradients (d is a constant), so the networks are differentiated at s_0 alone: ``jax.vjp``
    keeps the forward pass at s_0, and the other n - 1 observations (plus the bootstrap observation) go through a
    plain forward pass with no backward.
    """
    data, length = batch.data, batch.length
    n = data.reward.shape[1]
    first_obs, first_action = data.obs[:, 0], data.action[:, 0]
    last = length - 1
    bootstrap_obs = jnp.take_along_axis(data.next_obs, last[:, None, None], axis=1)[:, 0]  # [B, obs_dim]
    terminated_last = jnp.take_along_axis(data.terminated, last[:, None], axis=1)[:, 0]

    mean_first, actor_vjp = jax.vjp(lambda params: actor_apply(params, first_obs), actor_params)
    mean_later = actor_apply(actor_params, data.obs[:, 1:])
    means = jnp.concatenate([mean_first[:, None], mean_later], axis=1)  # [B, n, action_dim]
    log_prob_now = gaussian_log_prob(data.action, means, schedule.std)

    value_first, critic_vjp = jax.vjp(lambda params: critic_apply(params, first_obs), critic_params)
    value_rest = critic_apply(critic_params, jnp.concatenate([data.obs[:, 1:], bootstrap_obs[:, None]], axis=1))
    values = jnp.concatenate([value_first[:, None], value_rest[:, : n - 1]], axis=1)  # [B, n]

    log_rho = losses.log_importance_ratios(
        log_prob_now, data.log_prob, data.new, data.forced, schedule.p, data.p, length
    )
    weights, log_is = losses.truncated_weights(log_rho, hyper.b)
    advantages = losses.n_step_advantages(
        data.reward, values, value_rest[:, n - 1], terminated_last, length, hyper.gamma
    )
    d = losses.weighted_advantage(weights, advantages)

    def actor_objective(mean):
        log_prob = gaussian_log_prob(first_action, mean, schedule.std)
        return losses.actor_loss(log_prob, mean, d, hyper.bound_penalty)

    def critic_objective(value):
        return losses.critic_loss(value, d)

    actor_loss, mean_grad = jax.value_and_grad(actor_objective)(mean_first)
    critic_loss, value_grad = jax.value_and_grad(critic_objective)(value_first)
    (actor_grads,) = actor_vjp(mean_grad)
    (critic_grads,) = critic_vjp(value_grad)
    metrics = {
        "actor_loss": actor_loss,
        "critic_loss": critic_loss,
        "mean_weight": jnp.mean(weights),
        "truncated_fraction": jnp.mean(log_is > jnp.log(hyper.b)),
        "mean_abs_d": jnp.mean(jnp.abs(d)),
        **weight_diagnostics(weights, losses.valid_mask(length, n), hyper.b),
        "mean_value": jnp.mean(value_first),
        "mean_length": jnp.mean(length.astype(jnp.float32)),
    }
    return actor_grads, critic_grads, metrics


def make_acer(env: VecEnv, config: AcerConfig) -> Acer:
    return Acer(
        env=env,
        config=config,
        actor=MLP(config.hidden_sizes, env.action_size, config.activation,
                  output_init=Scaled(normc_init, config.actor_output_scale)),
        critic=Critic(config.hidden_sizes, config.activation),
        optimizer=optax.scale_by_adam(b1=0.9, b2=0.999, eps=config.adam_eps),
    )


def plan_acer(cfg: Any, num_envs: int) -> tuple[AcerConfig, Hyper]:
    """The static AcerConfig and the swept Hyper of algo=susacer / algo=acer, every field checked (ConfigError)."""
    n = number(cfg, "algo.n", integer=True, low=1)
    replay_plan = plan_replay(cfg, num_envs, window=n)
    hidden_sizes, activation = plan_networks(cfg)
    e0, te = plan_schedule(cfg, plain=value_at(cfg, "algo.name") == "acer")
    hyper = make_hyper(
        e0=e0,
        te=te,
        actor_lr=number(cfg, "algo.actor_lr", low=0, low_open=True),
        critic_lr=number(cfg, "algo.critic_lr", low=0, low_open=True),
        b=number(cfg, "algo.b", low=0, low_open=True),
        sigma0=number(cfg, "algo.sigma0", low=0, low_open=True),
        gamma=number(cfg, "algo.gamma", low=0, low_open=True, high=1),
        bound_penalty=number(cfg, "algo.bound_penalty", low=0),
    )
    config = AcerConfig(
        n=n,
        hidden_sizes=hidden_sizes,
        activation=activation,
        **replay_plan._asdict(),
        adam_eps=number(cfg, "algo.adam_eps", low=0, low_open=True),
        scale_std=bool(value_at(cfg, "algo.scale_std")),
        # A run folder from before the option existed ran without it.
        normalize_obs=flag(cfg, "algo.normalize_obs", missing=False),
        actor_output_scale=number(cfg, "algo.actor_output_scale", low=0, low_open=True, missing=1.0),
        lr_decay_cycles=plan_lr_decay(cfg, num_envs * replay_plan.vector_steps_per_cycle),
        **plan_hold_schedule(cfg),
    )
    return config, hyper


def plan_hold_schedule(cfg: Any) -> dict[str, Any]:
    """AcerConfig's schedule fields from algo.schedule, schedule_clock, arms, arms_te, bandit_window and
    bandit_floor, checked (ConfigError); a config from before they existed runs the linear schedule on the total
    clock, as it did."""
    schedule = choice(cfg, "algo.schedule", hold_schedules.SCHEDULES, missing="linear")
    clock = choice(cfg, "algo.schedule_clock", hold_schedules.CLOCKS, missing="total")
    if schedule == "linear":
        return {"schedule_clock": clock}
    name = value_at(cfg, "algo.name")
    if name != "susacer":
        raise ConfigError(f"algo.schedule={schedule} is for algo=susacer (algo={name} chooses a new action every "
                          f"step); allowed here: linear")
    arms = _arms(cfg)
    arms_te = number(cfg, "algo.arms_te", low=0)
    window = number(cfg, "algo.bandit_window", integer=True, low=1)
    floor = number(cfg, "algo.bandit_floor", low=0, high=1)
    return {"schedule": schedule, "schedule_clock": clock, "arms": arms, "arms_te": arms_te,
            "bandit_window": window, "bandit_floor": floor}


def _arms(cfg: Any) -> tuple[float, ...]:
    """algo.arms: a non-empty list of distinct expected hold lengths, each >= 1."""
    arms = value_at(cfg, "algo.arms")
    if isinstance(arms, str) or not hasattr(arms, "__len__") or len(arms) == 0:
        raise ConfigError(f"algo.arms={arms!r} must be a non-empty list of expected hold lengths, each >= 1")
    values = []
    for arm in arms:
        if isinstance(arm, bool) or not isinstance(arm, int | float) or not arm >= 1 or arm == float("inf"):
            raise ConfigError(f"algo.arms={list(arms)!r} must be a non-empty list of expected hold lengths, "
                              f"each >= 1 (E < 1 is not a hold)")
        values.append(float(arm))
    if len(set(values)) != len(values):
        raise ConfigError(f"algo.arms={list(arms)!r} must not repeat an expected hold length")
    return tuple(values)


def arm_name(expected_hold: float) -> str:
    """An arm's name in metrics.csv: ``E`` and its initial expected hold (E1, E2, E2.5)."""
    return f"E{expected_hold:g}"


def weight_diagnostics(weights: jax.Array, valid: jax.Array, b: jax.Array) -> dict[str, jax.Array]:
    """How far the truncated weights spread over the steps of a minibatch that are inside their windows.

    Args: weights: [B, n] truncated weights; valid: [B, n] bool, the step is inside its window; b: [] the bound.
    Returns: the 95th percentile of the weights and the fraction above b / 2 (tanh truncation bends from there).
    """
    count = jnp.maximum(jnp.sum(valid), 1)
    return {
        "weight_p95": jnp.nanpercentile(jnp.where(valid, weights, jnp.nan), 95.0),
        "weight_above_half_b": jnp.sum(valid & (weights > b / 2)) / count,
    }
