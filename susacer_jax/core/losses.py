"""SusACER's update formulas (docs/algorithm.md, "Importance weights" and "The update"), as small pure functions
over a minibatch of trajectories.

Shapes: B = batch of trajectories, n = trajectory length; index j = 0..n-1 is the step inside a trajectory and
m = 1..n the number of steps an estimate uses (stored at index m-1). ``length`` L is the valid length of each
trajectory (cut at its episode's end); steps j >= L belong to another episode and never contribute.
"""

import jax
import jax.numpy as jnp


def valid_mask(length: jax.Array, n: int) -> jax.Array:
    """[B] lengths -> [B, n] bool, True for steps j < L."""
    return jnp.arange(n)[None, :] < length[:, None]


def log_importance_ratios(
    log_prob_now: jax.Array,
    log_prob_behaviour: jax.Array,
    new: jax.Array,
    forced: jax.Array,
    p_now: jax.Array,
    p_behaviour: jax.Array,
    length: jax.Array,
) -> jax.Array:
    """log rho_j of every step, 0 for j >= L (so that the products hold their value past the episode end).

    - j = 0: log pi(a_0|s_0) - log pi_0(a_0|s_0) (a trajectory starts at an agent step by construction);
    - j >= 1, sustained: log (1 - p) - log (1 - p_j)  (-inf once p = 1: old sustained data then stops counting);
    - j >= 1, new, not forced: log (p / p_j) + log pi ratio;
    - j >= 1, new, forced: the log pi ratio alone.

    Args:
      log_prob_now: [B, n] log pi_a(a_j|s_j; theta, sigma) under the current policy.
      log_prob_behaviour: [B, n] the same under the policy that collected the step.
      new, forced: [B, n] bool flags stored with the step.
      p_now: [] current new-action probability; p_behaviour: [B, n] the one at collection time.
      length: [B] valid length L.
    Returns: [B, n].
    """
    n = log_prob_now.shape[1]
    first = jnp.arange(n)[None, :] == 0
    policy_ratio = log_prob_now - log_prob_behaviour
    # log(1 - p) is -inf at p = 1, which is the intended zero weight; it is selected only on sustained steps.
    sustained = jnp.log1p(-p_now) - jnp.log1p(-p_behaviour)
    chosen = jnp.log(p_now) - jnp.log(p_behaviour) + policy_ratio
    log_rho = jnp.where(first | forced, policy_ratio, jnp.where(new, chosen, sustained))
    return jnp.where(valid_mask(length, n), log_rho, 0.0)


def truncated_weights(log_rho: jax.Array, b: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Soft-truncated importance weights rho^m = b * tanh(IS^m / b), IS^m = prod_{j<m} rho_j, for m = 1..n.

    Args: log_rho: [B, n]; b: [] truncation level (> 0).
    Returns: (rho [B, n], log_is [B, n]) with log IS^m at index m-1.
    """
    log_is = jnp.cumsum(log_rho, axis=1)
    return b * jnp.tanh(jnp.exp(log_is) / b), log_is


def n_step_advantages(
    rewards: jax.Array,
    values: jax.Array,
    bootstrap_value: jax.Array,
    terminated: jax.Array,
    length: jax.Array,
    gamma: jax.Array,
) -> jax.Array:
    """A^m = sum_{i<m} gamma^i r_i + gamma^m V(s_m) - V(s_0) for m = 1..n, held at A^L for m > L.

    V(s_m) for m < L is the critic at the stored observation s_m; at m = L it is 0 if the trajectory's last step
    terminated, else V of the observation that followed it (the true final observation after a truncation, the
    next observation otherwise).

    Args:
      rewards: [B, n]; values: [B, n] V(s_j) of the stored observations.
      bootstrap_value: [B] V(next observation of step L-1).
      terminated: [B] bool, step L-1 ended in a terminal state.
      length: [B] L; gamma: [] discount.
    Returns: [B, n] with A^m at index m-1.
    """
    n = rewards.shape[1]
    valid = valid_mask(length, n)
    steps = jnp.arange(n)
    discounted_returns = jnp.cumsum(jnp.where(valid, rewards, 0.0) * gamma**steps, axis=1)  # index m-1: sum_{i<m}
    horizon = jnp.minimum(steps[None, :] + 1, length[:, None])  # m_eff = min(m, L), [B, n]
    # V(s_k) for k = 1..n-1 at index k-1, then the bootstrap where k = L.
    later_values = jnp.concatenate([values[:, 1:], jnp.zeros_like(values[:, :1])], axis=1)
    final_value = jnp.where(terminated, 0.0, bootstrap_value)[:, None]
    tail_value = jnp.where(horizon == length[:, None], final_value, later_values)
    # For m > L both the return and the tail value are read at m_eff = L.
    returns_at_horizon = jnp.take_along_axis(discounted_returns, horizon - 1, axis=1)
    tail_at_horizon = jnp.take_along_axis(tail_value, horizon - 1, axis=1)
    return returns_at_horizon + gamma**horizon * tail_at_horizon - values[:, :1]


def weighted_advantage(weights: jax.Array, advantages: jax.Array) -> jax.Array:
    """d = (1/n) sum_{m=1..n} rho^m A^m, a constant (stop-gradient) per trajectory: [B, n] x [B, n] -> [B]."""
    return jax.lax.stop_gradient(jnp.mean(weights * advantages, axis=1))


def critic_loss(value_first: jax.Array, d: jax.Array) -> jax.Array:
    """Minimising -mean V(s_0) d ascends V(s_0; nu) d (a semi-gradient: d is constant). [B], [B] -> []."""
    return -jnp.mean(value_first * d)


def bound_penalty(mean: jax.Array, bound: float = 1.0) -> jax.Array:
    """sum_k max(0, |mu_k| - bound)^2 per sample: [B, action_dim] -> [B] (the released code's penalty)."""
    return jnp.sum(jnp.maximum(jnp.abs(mean) - bound, 0.0) ** 2, axis=-1)


def actor_loss(
    log_prob_first: jax.Array, mean_first: jax.Array, d: jax.Array, penalty_coef: jax.Array
) -> jax.Array:
    """-mean log pi(a_0|s_0; theta) d + penalty_coef * mean bound_penalty(mu(s_0)).

    Args: log_prob_first: [B]; mean_first: [B, action_dim]; d: [B]; penalty_coef: [].
    """
    return -jnp.mean(log_prob_first * d) + penalty_coef * jnp.mean(bound_penalty(mean_first))


# ---------------------------------------------------------------------------------------------------------------
# PPO (susacer_jax.algos.ppo). Shapes: T = rollout horizon (vector steps), N = environments, M = minibatch size.
# ---------------------------------------------------------------------------------------------------------------


def gae_advantages(
    rewards: jax.Array,
    values: jax.Array,
    final_values: jax.Array,
    terminated: jax.Array,
    truncated: jax.Array,
    gamma: jax.Array,
    gae_lambda: jax.Array,
) -> jax.Array:
    """Generalised advantage estimates A_t = sum_k (gamma lambda)^k delta_{t+k}, cut at episode ends.

    delta_t = r_t + gamma V'_t - V(s_t), where V'_t is 0 if step t terminated and otherwise V of the observation
    step t reached (``final_values``: the true final observation after a truncation, the next observation s_{t+1}
    inside an episode and at the rollout's end). The sum stops after any episode end (terminated or truncated),
    since the next stored step belongs to a new episode.

    Args:
      rewards, values, final_values: [T, N] (values: V(s_t) of the stored observations).
      terminated, truncated: [T, N] bool.
      gamma, gae_lambda: [] discount and GAE lambda.
    Returns: [T, N] advantages (the value targets are advantages + values).
    """
    next_values = jnp.where(terminated, 0.0, final_values)
    deltas = rewards + gamma * next_values - values
    continues = 1.0 - (terminated | truncated).astype(rewards.dtype)

    def backward(later_advantage, step):
        delta, cont = step
        advantage = delta + gamma * gae_lambda * cont * later_advantage
        return advantage, advantage

    _, advantages = jax.lax.scan(backward, jnp.zeros_like(rewards[0]), (deltas, continues), reverse=True)
    return advantages


def normalize_advantages(advantages: jax.Array, eps: float = 1e-8) -> jax.Array:
    """(A - mean A) / (std A + eps) over a minibatch [M] (population std, ddof 0)."""
    return (advantages - jnp.mean(advantages)) / (jnp.std(advantages) + eps)


def clipped_surrogate_loss(log_ratio: jax.Array, advantages: jax.Array, clip: jax.Array) -> jax.Array:
    """PPO's clipped objective, negated: -mean min(r A, clip(r, 1 - eps, 1 + eps) A), r = exp(log_ratio).

    Args: log_ratio: [M] log pi(a|s) - log pi_old(a|s); advantages: [M]; clip: [] epsilon.
    Returns: [].
    """
    ratio = jnp.exp(log_ratio)
    clipped = jnp.clip(ratio, 1.0 - clip, 1.0 + clip)
    return -jnp.mean(jnp.minimum(ratio * advantages, clipped * advantages))


VALUE_CLIP_MODES = ("loss", "delta")


def clipped_value_loss(
    values: jax.Array, old_values: jax.Array, targets: jax.Array, value_clip: jax.Array, mode: str = "loss"
) -> jax.Array:
    """Squared value error with one of two clippings (``value_clip`` = inf disables either):

    - ``"loss"``: mean min((V - R)^2, value_clip), RLlib's ``vf_clip_param`` (the squared error of each sample is
      clipped; a clipped sample gives no gradient);
    - ``"delta"``: mean (V_old + clip(V - V_old, -value_clip, value_clip) - R)^2, Stable-Baselines3's
      ``clip_range_vf`` (the prediction may move at most value_clip from the rollout's value).

    Args: values: [M] V(s) now; old_values: [M] V(s) at collection; targets: [M] R = A + V_old; value_clip: [].
    Returns: [] (no 1/2 factor; the caller's value coefficient weighs it).
    """
    if mode == "loss":
        return jnp.mean(jnp.minimum((values - targets) ** 2, value_clip))
    if mode == "delta":
        moved = old_values + jnp.clip(values - old_values, -value_clip, value_clip)
        return jnp.mean((moved - targets) ** 2)
    raise ValueError(f"value clip mode {mode!r} is not one of: {', '.join(VALUE_CLIP_MODES)}")


def approximate_kl(log_ratio: jax.Array) -> jax.Array:
    """KL(pi_old || pi) estimated as mean((r - 1) - log r) over samples of pi_old (Schulman's k3, as SB3).

    Args: log_ratio: [M] log pi(a|s) - log pi_old(a|s). Returns: [].
    """
    return jnp.mean(jnp.expm1(log_ratio) - log_ratio)
