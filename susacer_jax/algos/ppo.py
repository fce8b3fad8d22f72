"""PPO (clipped surrogate, GAE, value clipping, epochs x minibatches, target-KL early stop) as pure functions over
one TrainState pytree, on the same environment layer, evaluator and run folder as SusACER.

A cycle is one rollout of ``horizon`` vector steps over every environment (kept in a rollout array, not the replay
buffer; on an env split over CPU devices each device steps its own environments for the whole rollout, see
``algos/parallel.py``), then ``epochs`` passes over it in shuffled minibatches of ``minibatch_size`` environment steps.
The jitted training chunk is ``lax.scan`` over cycles, as for ACER; the numbers a sweep varies live in
``TrainState.hyper``.

Choices where the paper is silent or ambiguous (the paper's PPO numbers most likely came from RLlib runs: its
"value clipping 10 / target KL 0.01" are RLlib's ``vf_clip_param`` and ``kl_target`` defaults; docs/algorithm.md,
"PPO" and "The paper's PyBullet protocol"):

- *Value clipping* ``value_clip`` with ``value_clip_mode="loss"`` (default) clips each sample's squared value error
  at ``value_clip``, as RLlib's ``vf_clip_param``; ``"delta"`` is Stable-Baselines3's ``clip_range_vf`` instead (the
  new value may move at most ``value_clip`` from the rollout's value). ``None`` in the config disables it.
- *Target KL* stops a rollout's updates early, the Stable-Baselines3 rule: before each minibatch step the
  approximate KL between the rollout's policy and the current one on that minibatch (``losses.approximate_kl``) is
  compared with ``1.5 * target_kl``; from the first minibatch above it, that step and every later step of the
  rollout (this epoch and the remaining ones) are skipped. Inside jit the skipped steps are masked (a ``lax.cond``
  that leaves parameters and optimiser state as they are). RLlib instead adapts a KL penalty towards its
  ``kl_target``; that is not implemented.
- GAE targets are computed once per rollout (SB3), with V(s) and V(final obs) from the critic after the rollout;
  the behaviour log-probabilities are the ones at collection. On truncation the advantage bootstraps from
  V(true final observation); on termination from 0.
- Advantages are normalised per minibatch (population std + 1e-8); the policy is a Gaussian with a state-
  independent learnt log-std (initial ``init_log_std``), unclipped in the loss (the env clips actions); the
  evaluation policy is the mean. Loss = surrogate + value_coef * value loss - entropy_coef * entropy, one Adam
  (eps 1e-5) over policy, log-std and critic, global gradient norm clipped at ``max_grad_norm`` (SB3's defaults).
- Observation normalisation (optional): running mean/variance of every collected observation, updated after each
  rollout before its update, clipped to +-10. The statistics live in ``actor_params`` so the evaluator, which
  receives ``actor_params``, normalises exactly as training does.
- *Learning-rate annealing* (``lr_schedule="linear"``, CleanRL's and SB3's common choice): the r-th rollout (from 0)
  steps with ``lr * (1 - r / R)``, R the rollouts of ``total_timesteps``, so the last planned one steps with lr / R;
  rollouts past R (a budget rounded up to whole evaluations, an extended run) keep lr / R. A run extended with a
  larger ``total_timesteps`` therefore anneals over the new budget from where it is.
- ``TrainState.updates`` counts scheduled minibatch steps (epochs x minibatches per rollout, the same at every point
  of a sweep); the fraction actually applied after the KL stop is the metric ``update_fraction``.
"""

import dataclasses
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax.linen.initializers import orthogonal

from envs import EnvState, VecEnv
from susacer_jax.algos import parallel
from susacer_jax.algos.common import adam_step, all_finite, linear_decay, swept_arrays, track_episodes
from susacer_jax.config import ConfigError, choice, flag, number, plan_lr_decay, plan_networks, value_at
from susacer_jax.core import losses, normalization
from susacer_jax.core.distributions import gaussian_entropy, gaussian_log_prob
from susacer_jax.core.networks import MLP, Critic


@dataclasses.dataclass(frozen=True)
class PpoConfig:
    """Static settings: they fix array shapes or the program's structure, so changing one recompiles."""

    num_envs: int = 1
    horizon: int = 2048  # vector steps per rollout
    minibatch_size: int = 64  # environment steps per minibatch; divides num_envs * horizon
    epochs: int = 10
    hidden_sizes: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    normalize_obs: bool = False
    value_clip_mode: str = "loss"  # losses.VALUE_CLIP_MODES
    value_coef: float = 0.5
    max_grad_norm: float = 0.5
    adam_eps: float = 1e-5
    init_log_std: float = 0.0
    anneal_rollouts: int = 0  # R of the linear learning-rate schedule; 0 keeps the learning rate constant

    @property
    def num_minibatches(self) -> int:
        return self.num_envs * self.horizon // self.minibatch_size

    @property
    def vector_steps_per_cycle(self) -> int:
        return self.horizon

    @property
    def updates_per_cycle(self) -> int:
        return self.epochs * self.num_minibatches


class Hyper(NamedTuple):
    """Numbers a sweep varies, each a float32 array ([] for one run, [sweep] under vmap); inf disables a clip."""

    lr: jax.Array
    clip: jax.Array
    gae_lambda: jax.Array
    gamma: jax.Array
    target_kl: jax.Array
    value_clip: jax.Array
    entropy_coef: jax.Array


def make_hyper(**values: float) -> Hyper:
    return swept_arrays(Hyper, **values)


class ActorParams(NamedTuple):
    """What the evaluation policy needs: the mean network, the log-std [action_dim] and the observation statistics."""

    policy: Any
    log_std: jax.Array
    obs_stats: normalization.RunningStats


class TrainState(NamedTuple):
    """Everything a run needs to continue."""

    actor_params: ActorParams
    critic_params: Any
    opt_state: Any  # Adam over (policy, log_std, critic)
    env_state: EnvState
    episode_return: jax.Array  # [num_envs] return of the running training episode
    env_steps: jax.Array  # [] int32, environment steps collected, summed over environments
    updates: jax.Array  # [] int32, minibatch steps scheduled (skipped ones after a KL stop included)
    key: jax.Array
    hyper: Hyper


class Rollout(NamedTuple):
    """One rollout, leaves [T, N, ...] (T = horizon, N = num_envs); observations raw (not normalised)."""

    obs: jax.Array  # [T, N, obs_dim]
    action: jax.Array  # [T, N, action_dim]
    log_prob: jax.Array  # [T, N] behaviour log-density at collection
    reward: jax.Array  # [T, N]
    terminated: jax.Array  # [T, N] bool
    truncated: jax.Array  # [T, N] bool
    final_obs: jax.Array  # [T, N, obs_dim] the observation each step reached (true final obs at episode ends)


class Batch(NamedTuple):
    """Flat training samples, leaves [S, ...] (S = T * N, or M = minibatch_size inside a minibatch)."""

    obs: jax.Array
    action: jax.Array
    log_prob: jax.Array  # behaviour log pi(a|s)
    value: jax.Array  # V(s) after the rollout (the "old" value of value clipping)
    advantage: jax.Array  # GAE, not normalised
    target: jax.Array  # advantage + value


class Trainable(NamedTuple):
    policy: Any
    log_std: jax.Array
    critic: Any


def _trainable(state: TrainState) -> Trainable:
    return Trainable(state.actor_params.policy, state.actor_params.log_std, state.critic_params)


@dataclasses.dataclass(frozen=True)
class Ppo:
    """The PPO functions for one environment and one static config (closures over the networks)."""

    env: VecEnv
    config: PpoConfig
    policy: MLP
    critic: Critic
    optimizer: optax.GradientTransformation

    # ---- acting --------------------------------------------------------------------------------------------
    def _inputs(self, obs_stats: normalization.RunningStats, obs: jax.Array) -> jax.Array:
        return normalization.normalize(obs_stats, obs) if self.config.normalize_obs else obs

    def mean_action(self, actor_params: ActorParams, obs: jax.Array) -> jax.Array:
        """The evaluation policy: obs [..., obs_dim] -> mean action [..., action_dim]."""
        return self.policy.apply(actor_params.policy, self._inputs(actor_params.obs_stats, obs))

    def init(self, key: jax.Array, hyper: Hyper) -> TrainState:
        env_key, policy_key, critic_key, key = jax.random.split(key, 4)
        env_state = self.env.reset(env_key)
        obs_stats = normalization.init_stats(self.env.obs_size)
        inputs = self._inputs(obs_stats, env_state.obs[:1])
        actor_params = ActorParams(
            policy=self.policy.init(policy_key, inputs),
            log_std=jnp.full((self.env.action_size,), self.config.init_log_std, jnp.float32),
            obs_stats=obs_stats,
        )
        critic_params = self.critic.init(critic_key, inputs)
        return TrainState(
            actor_params=actor_params,
            critic_params=critic_params,
            opt_state=self.optimizer.init(Trainable(actor_params.policy, actor_params.log_std, critic_params)),
            env_state=env_state,
            episode_return=jnp.zeros((self.env.num_envs,)),
            env_steps=jnp.zeros((), jnp.int32),
            updates=jnp.zeros((), jnp.int32),
            key=key,
            hyper=hyper,
        )

    def begin_episodes(self, state: TrainState, key: jax.Array) -> TrainState:
        """Fresh episodes on every training environment, from ``env.reset(key)`` (called between cycles, so no
        rollout spans the cut; see off_policy.begin_episodes for why)."""
        return state._replace(env_state=self.env.reset(key), episode_return=jnp.zeros_like(state.episode_return))

    def collect_step(self, env: VecEnv, actor_params: ActorParams, carry: tuple[EnvState, jax.Array],
                     noise: jax.Array) -> tuple[tuple[EnvState, jax.Array], tuple[Rollout, dict]]:
        """One vector step of ``env`` (this agent's env, or one device's share of it) with the Gaussian policy.

        carry: (env_state, episode_return [n]); noise: [n, action_dim] standard normal. Returns the new carry and the
        step's rollout entry [n, ...] with its finished-episode counts.
        """
        env_state, episode_return = carry
        obs = env_state.obs
        mean = self.mean_action(actor_params, obs)
        std = jnp.exp(actor_params.log_std)
        action = mean + std * noise
        env_state, result = env.step(env_state, action)
        ended = result.terminated | result.truncated
        episode_return, finished_sum, finished = track_episodes(episode_return, result.reward, ended)
        entry = Rollout(
            obs=obs,
            action=action,
            log_prob=gaussian_log_prob(action, mean, std),
            reward=result.reward,
            terminated=result.terminated,
            truncated=result.truncated,
            final_obs=result.final_obs,
        )
        info = {"finished_return_sum": finished_sum, "finished_episodes": finished}
        return (env_state, episode_return), (entry, info)

    def rollout(self, state: TrainState) -> tuple[TrainState, Rollout, dict]:
        """``horizon`` vector steps: the rollout [T, N, ...] and its finished-episode counts (summed).

        Every step draws the noise of all N environments from its own key and takes the rows of the environments it
        steps (``rows``: all of them on one device; on a split env each device steps its own environments for the
        whole rollout, ``parallel.on_env_shares``), so the numbers are those of one device.
        """
        key, rollout_key = jax.random.split(state.key)
        num_envs, action_size = self.env.num_envs, self.env.action_size

        def steps(env: VecEnv, carry, shared, rows):
            actor_params, step_keys = shared

            def step(carry, step_key):
                noise = rows(jax.random.normal(step_key, (num_envs, action_size)))
                return self.collect_step(env, actor_params, carry, noise)

            carry, (rollout, info) = jax.lax.scan(step, carry, step_keys)
            return carry, rollout, jax.tree.map(jnp.sum, info)

        step_keys = jax.random.split(rollout_key, self.config.horizon)
        (env_state, episode_return), rollout, info = parallel.on_env_shares(
            steps, self.env, (state.env_state, state.episode_return), (state.actor_params, step_keys)
        )
        state = state._replace(
            env_state=env_state,
            episode_return=episode_return,
            env_steps=state.env_steps + self.config.horizon * num_envs,
            key=key,
        )
        return state, rollout, info

    # ---- learning ------------------------------------------------------------------------------------------
    def training_batch(self, state: TrainState, rollout: Rollout) -> tuple[TrainState, Batch]:
        """Update the observation statistics with the rollout, then values, GAE and targets; flattened to [T*N]."""
        # Whole on every device from here on: the update runs whole on each device (see minibatch_step).
        rollout = parallel.gathered(self.env, rollout)
        obs_stats = state.actor_params.obs_stats
        if self.config.normalize_obs:
            obs_stats = normalization.update_stats(obs_stats, rollout.obs)
            state = state._replace(actor_params=state.actor_params._replace(obs_stats=obs_stats))
        both = jnp.stack([rollout.obs, rollout.final_obs])  # [2, T, N, obs_dim], one critic pass
        values, final_values = self.critic.apply(state.critic_params, self._inputs(obs_stats, both))
        advantages = losses.gae_advantages(
            rollout.reward, values, final_values, rollout.terminated, rollout.truncated,
            state.hyper.gamma, state.hyper.gae_lambda,
        )
        batch = Batch(rollout.obs, rollout.action, rollout.log_prob, values, advantages, advantages + values)
        return state, jax.tree.map(lambda x: x.reshape(-1, *x.shape[2:]), batch)

    def loss(self, trainable: Trainable, obs_stats, batch: Batch, hyper: Hyper) -> tuple[jax.Array, dict]:
        """The PPO loss of one minibatch [M] and its diagnostics."""
        inputs = self._inputs(obs_stats, batch.obs)
        mean = self.policy.apply(trainable.policy, inputs)
        log_ratio = gaussian_log_prob(batch.action, mean, jnp.exp(trainable.log_std)) - batch.log_prob
        policy_loss = losses.clipped_surrogate_loss(
            log_ratio, losses.normalize_advantages(batch.advantage), hyper.clip
        )
        values = self.critic.apply(trainable.critic, inputs)
        value_loss = losses.clipped_value_loss(
            values, batch.value, batch.target, hyper.value_clip, self.config.value_clip_mode
        )
        entropy = gaussian_entropy(trainable.log_std)
        total = policy_loss + self.config.value_coef * value_loss - hyper.entropy_coef * entropy
        log_ratio = jax.lax.stop_gradient(log_ratio)
        return total, {
            "policy_loss": policy_loss,
            "value_loss": value_loss,
            "entropy": entropy,
            "approx_kl": losses.approximate_kl(log_ratio),
            "clip_fraction": jnp.mean(jnp.abs(jnp.expm1(log_ratio)) > hyper.clip),
        }

    def minibatch_step(self, carry, minibatch: Batch, obs_stats, hyper: Hyper):
        """One gradient step, unless the rollout's KL stop has triggered (now or at an earlier minibatch).

        carry: (trainable, opt_state, stopped []); returns the new carry and (applied [], diagnostics).
        """

        # One device's code: the minibatch is whole on every device of a split env (parallel.gathered says why).
        def step(carry):
            trainable, opt_state, _ = carry
            grads, info = jax.grad(self.loss, has_aux=True)(trainable, obs_stats, minibatch, hyper)
            stop = info["approx_kl"] > 1.5 * hyper.target_kl  # SB3: checked before this minibatch's step
            new_trainable, new_opt_state = adam_step(self.optimizer, trainable, opt_state, grads, hyper.lr)
            keep = lambda old, new: jax.tree.map(lambda o, n: jnp.where(stop, o, n), old, new)
            return (keep(trainable, new_trainable), keep(opt_state, new_opt_state), stop), (~stop, info)

        def skip(carry):
            info = jax.tree.map(jnp.zeros_like, jax.eval_shape(step, carry)[1][1])
            return carry, (jnp.zeros((), bool), info)

        return jax.lax.cond(carry[2], skip, step, carry)

    def learn(self, state: TrainState, batch: Batch) -> tuple[TrainState, dict]:
        """``epochs`` shuffled passes over the batch [T*N] in minibatches; diagnostics averaged over applied steps."""
        config = self.config
        key, *epoch_keys = jax.random.split(state.key, config.epochs + 1)
        obs_stats, hyper = state.actor_params.obs_stats, state.hyper
        if config.anneal_rollouts:
            rollouts_done = state.updates // config.updates_per_cycle
            hyper = hyper._replace(lr=hyper.lr * linear_decay(rollouts_done, config.anneal_rollouts))

        def epoch(carry, epoch_key):
            order = jax.random.permutation(epoch_key, config.num_envs * config.horizon)
            order = order.reshape(config.num_minibatches, config.minibatch_size)
            minibatches = jax.tree.map(lambda x: x[order], batch)  # leaves [num_minibatches, M, ...]
            return jax.lax.scan(lambda c, mb: self.minibatch_step(c, mb, obs_stats, hyper), carry, minibatches)

        carry = (_trainable(state), state.opt_state, jnp.zeros((), bool))
        (trainable, opt_state, _), (applied, info) = jax.lax.scan(epoch, carry, jnp.stack(epoch_keys))
        weight = applied.astype(jnp.float32)
        denominator = jnp.maximum(jnp.sum(weight), 1.0)
        metrics = {k: jnp.sum(v * weight) / denominator for k, v in info.items()}
        metrics["update_fraction"] = jnp.mean(weight)
        metrics["lr"] = hyper.lr
        state = state._replace(
            actor_params=state.actor_params._replace(policy=trainable.policy, log_std=trainable.log_std),
            critic_params=trainable.critic,
            opt_state=opt_state,
            updates=state.updates + config.updates_per_cycle,
            key=key,
        )
        return state, metrics

    # ---- the jitted chunk ----------------------------------------------------------------------------------
    def cycle(self, state: TrainState, _=None) -> tuple[TrainState, dict]:
        """One rollout and its update."""
        state, rollout, collect_info = self.rollout(state)
        state, batch = self.training_batch(state, rollout)
        state, metrics = self.learn(state, batch)
        values, targets = batch.value, batch.target
        metrics["explained_variance"] = 1.0 - jnp.var(targets - values) / jnp.maximum(jnp.var(targets), 1e-8)
        return state, collect_info | metrics

    def train_chunk(self, state: TrainState, num_cycles: int) -> tuple[TrainState, dict]:
        """``num_cycles`` rollouts and updates; episode counts summed, diagnostics averaged over the cycles."""
        if self.config.num_envs != self.env.num_envs:
            raise ValueError(f"PpoConfig.num_envs={self.config.num_envs} differs from the env's "
                             f"num_envs={self.env.num_envs}")
        state, info = jax.lax.scan(self.cycle, state, None, length=num_cycles)
        summed = {k: jnp.sum(info.pop(k)) for k in ("finished_return_sum", "finished_episodes")}
        return state, {
            **summed,
            **{k: jnp.mean(v) for k, v in info.items()},
            "action_std": jnp.mean(jnp.exp(state.actor_params.log_std)),
            "params_finite": all_finite((state.actor_params, state.critic_params)),
        }


def make_ppo(env: VecEnv, config: PpoConfig) -> Ppo:
    """The PPO agent on ``env``. Training needs ``env.num_envs == config.num_envs`` (the minibatch shapes are
    planned for it; ``train_chunk`` checks); acting with ``mean_action`` works on an env of any size, as
    evaluate and render use it on their own environments."""
    return Ppo(
        env=env,
        config=config,
        # Stable-Baselines3's initialisation: orthogonal, gain sqrt(2) in hidden layers, 0.01 / 1 at the outputs.
        policy=MLP(config.hidden_sizes, env.action_size, config.activation, orthogonal(2**0.5), orthogonal(0.01)),
        critic=Critic(config.hidden_sizes, config.activation, orthogonal(2**0.5), orthogonal(1.0)),
        optimizer=optax.chain(
            optax.clip_by_global_norm(config.max_grad_norm), optax.scale_by_adam(eps=config.adam_eps)
        ),
    )


def plan_ppo(cfg: Any, num_envs: int) -> tuple[PpoConfig, Hyper]:
    """Check the ``algo`` fields of a PPO config; one-line ConfigError naming the field. Builds nothing."""
    def optional_clip(path: str, **bounds) -> float:
        return math.inf if value_at(cfg, path) is None else number(cfg, path, **bounds)

    horizon = number(cfg, "algo.horizon", integer=True, low=1)
    minibatch_size = number(cfg, "algo.minibatch_size", integer=True, low=1)
    rollout_steps = num_envs * horizon
    if minibatch_size > rollout_steps or rollout_steps % minibatch_size:
        raise ConfigError(
            f"algo.minibatch_size={minibatch_size} must divide the rollout's num_envs * algo.horizon = "
            f"{num_envs} * {horizon} = {rollout_steps} environment steps"
        )
    hidden_sizes, activation = plan_networks(cfg)
    config = PpoConfig(
        num_envs=num_envs,
        horizon=horizon,
        minibatch_size=minibatch_size,
        epochs=number(cfg, "algo.epochs", integer=True, low=1),
        hidden_sizes=hidden_sizes,
        activation=activation,
        normalize_obs=flag(cfg, "algo.normalize_obs"),
        value_clip_mode=choice(cfg, "algo.value_clip_mode", losses.VALUE_CLIP_MODES),
        value_coef=number(cfg, "algo.value_coef", low=0),
        max_grad_norm=number(cfg, "algo.max_grad_norm", low=0, low_open=True),
        adam_eps=number(cfg, "algo.adam_eps", low=0, low_open=True),
        init_log_std=number(cfg, "algo.init_log_std"),
        anneal_rollouts=plan_lr_decay(cfg, rollout_steps),
    )
    hyper = make_hyper(
        lr=number(cfg, "algo.lr", low=0, low_open=True),
        clip=number(cfg, "algo.clip", low=0, low_open=True),
        gae_lambda=number(cfg, "algo.gae_lambda", low=0, high=1),
        gamma=number(cfg, "algo.gamma", low=0, low_open=True, high=1),
        target_kl=optional_clip("algo.target_kl", low=0, low_open=True),
        value_clip=optional_clip("algo.value_clip", low=0, low_open=True),
        entropy_coef=number(cfg, "algo.entropy_coef", low=0),
    )
    return config, hyper
