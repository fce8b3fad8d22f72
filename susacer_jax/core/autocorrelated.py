"""ACERAC's mathematics as small pure functions: AR(1) exploration noise, the exact joint density of a window of
noises, its importance ratio, the window's temporal-difference target and the actor/critic loss terms.

ACERAC (Actor-Critic with Experience Replay and Autocorrelated aCtions; Łyskawa & Wawrzyński, "ACERAC: Efficient
reinforcement learning in fine time discretization", IEEE TNNLS 2022) explores with an AR(1) noise instead of white
noise: a_t = mu(s_t) + xi_t, xi_t = alpha xi_{t-1} + sqrt(1 - alpha^2) sigma eps_t, restarted at episode starts. A
replayed window of n steps is corrected off-policy by one importance weight, the ratio of the joint Gaussian
densities of its noises xi_k = a_{t+k} - mu(s_{t+k}) under the current and the collecting actor, given the noise
of the step before the window. The critic is Q(s, u) with a noise-carrying argument u (the mean of the next action
given the noise so far), trained on an n-step temporal difference; the actor follows the window's score weighted by
that temporal difference, plus a Q path at the window's end.

Shapes: B = windows in a minibatch, n = window length, A = action dimension. Index k = 0..n-1 is the step t+k of a
window starting at t. ``length`` L (1 <= L <= n, [B] int) is the valid length, cut at the episode's end; entries
k >= L belong to another episode and contribute nothing. ``p`` ([B] bool) says whether the step t-1 before the
window exists in the same episode (its noise xi_{-1} then conditions the window). ``terminal`` ([B] bool) says that
step t+L-1 ended in an MDP terminal state (Q bootstraps with 0), as opposed to a time limit, a cut at the window's
length, or the newest stored step.

Noise scale: xi is kept in action units (sigma is applied in :func:`ar1_noise_step`), so the noise the actor adds
is exactly the a - mu that the density functions rebuild from replay. sigma is a constant of the algorithm, as in
the paper; a sigma that changed over time would make the stored noises no longer match the density's model.

Where this implementation deliberately differs from the authors' released code:
- Discounting: the window's return is sum_{k<L} gamma^k r_{t+k} + gamma^L Q_L, the standard n-step target. The
  released code weighs reward k by gamma^(k+1), an extra gamma on every reward that is in neither the n-step target
  nor the bootstrap's gamma^L.
- Windows cut short (L < n): the density is the exact one of the L valid noises (the L x L block of the
  covariance, equivalently the product of L conditionals). The released code keeps the full n x n precision matrix
  over zero-padded entries, which adds a spurious term to the quadratic form (the padded noises are treated as
  observed zeros) and sends actor gradient into the actor's output at the padding.
- The noise restarts at every episode start, a time limit included; the released code restarts it only after a
  terminal state. Either way the replay treats the step after any episode end as a fresh start (p = 0), which is
  exact only when the noise really restarted there.
"""

import math

import jax
import jax.numpy as jnp

from susacer_jax.core.distributions import gaussian_log_prob
from susacer_jax.core.losses import bound_penalty, critic_loss, truncated_weights, valid_mask

# ---------------------------------------------------------------------------------------------------------------
# Acting: the AR(1) noise
# ---------------------------------------------------------------------------------------------------------------


def ar1_noise_step(
    previous_xi: jax.Array, eps: jax.Array, episode_start: jax.Array, alpha: jax.Array, sigma: jax.Array
) -> jax.Array:
    """One step of every environment's AR(1) noise, in action units (a = mu(s) + xi).

    xi = sigma eps at an episode start, else alpha xi_prev + sqrt(1 - alpha^2) sigma eps: stationary, with marginal
    N(0, sigma^2) from the first step of an episode on and lag-1 correlation alpha (0 <= alpha < 1).

    Args:
      previous_xi: [N, A] the noise of each environment's previous step (ignored where an episode starts).
      eps: [N, A] standard-normal draws.
      episode_start: [N] bool, this step is the first of an episode.
      alpha: [] autocorrelation; sigma: [] or [A] the marginal std.
    Returns: [N, A].
    """
    carried = alpha * previous_xi + jnp.sqrt(1.0 - alpha**2) * sigma * eps
    return jnp.where(episode_start[:, None], sigma * eps, carried)


# ---------------------------------------------------------------------------------------------------------------
# The joint density of a window of noises and its importance ratio
# ---------------------------------------------------------------------------------------------------------------


def window_log_density(
    actions: jax.Array,
    means: jax.Array,
    previous_action: jax.Array,
    previous_mean: jax.Array,
    p: jax.Array,
    length: jax.Array,
    alpha: jax.Array,
    sigma: jax.Array,
) -> jax.Array:
    """log density of the window's L valid noises given the previous one, as a product of conditionals:

    log N(xi_0; p alpha xi_{-1}, (1 - p alpha^2) C) + sum_{1 <= k < L} log N(xi_k; alpha xi_{k-1}, (1 - alpha^2) C),

    with xi_k = a_{t+k} - mu(s_{t+k}), xi_{-1} = a_{t-1} - mu(s_{t-1}) and C = diag(sigma^2): the first factor is
    the stationary N(0, C) when p = 0. Equal to :func:`window_log_density_matrix` without a matrix inverse. Its
    gradient in ``means`` is Sigma^-1 (xi - eta) on the valid block (0 past it), the score the actor follows.

    Args:
      actions: [B, n, A] the stored actions a_{t+k}; means: [B, n, A] mu(s_{t+k}) under the actor being scored.
      previous_action: [B, A] a_{t-1}; previous_mean: [B, A] mu(s_{t-1}) under the same actor (both unused, and
        given no gradient, where p = 0).
      p: [B] bool; length: [B] int L; alpha: []; sigma: [] or [A].
    Returns: [B].
    """
    p = jnp.asarray(p, bool)
    xi = actions - means
    previous_xi = jnp.where(p[:, None], previous_action - previous_mean, 0.0)
    shifted = jnp.concatenate([previous_xi[:, None, :], xi[:, :-1, :]], axis=1)  # xi_{k-1}, [B, n, A]
    n = actions.shape[1]
    first = (jnp.arange(n) == 0)[None, :]  # [1, n]
    conditional_mean = alpha * shifted  # p alpha xi_{-1} at k = 0 (previous_xi is 0 where p = 0)
    # (1 - p alpha^2) at k = 0, (1 - alpha^2) after; as a std factor on sigma.
    scale = jnp.sqrt(jnp.where(first & ~p[:, None], 1.0, 1.0 - alpha**2))[..., None]  # [B, n, 1]
    log_factors = gaussian_log_prob(xi, conditional_mean, scale * sigma)  # [B, n]
    return jnp.sum(jnp.where(valid_mask(length, n), log_factors, 0.0), axis=1)


def window_covariance_factor(n: int, alpha: jax.Array, p: jax.Array) -> jax.Array:
    """Lambda_p, the window's noise covariance in units of C (the covariance of vec(xi) is Lambda_p kron C):
    Lambda_1[i, j] = alpha^|i-j| - alpha^(i+j+2) given xi_{-1}, Lambda_0[i, j] = alpha^|i-j| (stationary).

    Args: n: window length; alpha: []; p: [B] bool. Returns: [B, n, n].
    """
    k = jnp.arange(n)
    stationary = alpha ** jnp.abs(k[:, None] - k[None, :])
    conditioned = stationary - alpha ** (k[:, None] + k[None, :] + 2)
    return jnp.where(p[:, None, None], conditioned[None], stationary[None])


def window_log_density_matrix(
    actions: jax.Array,
    means: jax.Array,
    previous_action: jax.Array,
    previous_mean: jax.Array,
    p: jax.Array,
    length: jax.Array,
    alpha: jax.Array,
    sigma: jax.Array,
) -> jax.Array:
    """:func:`window_log_density` in the matrix form: log N(vec(xi); vec(eta), Sigma) on the L x L valid block,
    Sigma = Lambda_p kron C (:func:`window_covariance_factor`), eta_k = p alpha^(k+1) xi_{-1}, solved with a
    linear solve. A reference for the product form (it costs O((nA)^3) per window); same arguments and shapes.

    The valid block is taken without dynamic shapes: rows and columns past L are replaced by the identity and the
    residual there by 0, which adds exactly nothing to the quadratic form and to log det Sigma.
    """
    batch, n, action_dim = actions.shape
    p = jnp.asarray(p, bool)
    sigma_squared = jnp.broadcast_to(sigma**2, (action_dim,))
    covariance = jax.vmap(lambda lam: jnp.kron(lam, jnp.diag(sigma_squared)))(window_covariance_factor(n, alpha, p))
    valid = jnp.repeat(valid_mask(length, n), action_dim, axis=1)  # [B, nA], row-major vec(xi): index k A + a
    block = valid[:, :, None] & valid[:, None, :]
    covariance = jnp.where(block, covariance, jnp.eye(n * action_dim)[None])
    previous_xi = jnp.where(p[:, None], previous_action - previous_mean, 0.0)
    eta = alpha ** (jnp.arange(n) + 1.0)[None, :, None] * previous_xi[:, None, :]  # [B, n, A]
    residual = jnp.where(valid, (actions - means - eta).reshape(batch, n * action_dim), 0.0)
    quadratic = jnp.sum(residual * jnp.linalg.solve(covariance, residual[..., None])[..., 0], axis=1)
    _, log_det = jnp.linalg.slogdet(covariance)
    return -0.5 * (quadratic + log_det + length * action_dim * math.log(2 * math.pi))


def window_log_ratio(
    actions: jax.Array,
    means_now: jax.Array,
    means_old: jax.Array,
    previous_action: jax.Array,
    previous_mean_now: jax.Array,
    previous_mean_old: jax.Array,
    p: jax.Array,
    length: jax.Array,
    alpha: jax.Array,
    sigma: jax.Array,
) -> jax.Array:
    """log rho of each window: the current actor's window density over the collecting actor's (the old means are
    the mu(s) stored with each step at collection), both from :func:`window_log_density`.

    Args: actions, means_now, means_old: [B, n, A]; previous_action, previous_mean_now, previous_mean_old: [B, A];
      p: [B] bool; length: [B] int; alpha: []; sigma: [] or [A].
    Returns: [B].
    """
    now = window_log_density(actions, means_now, previous_action, previous_mean_now, p, length, alpha, sigma)
    old = window_log_density(actions, means_old, previous_action, previous_mean_old, p, length, alpha, sigma)
    return now - old


def truncated_window_weight(log_rho: jax.Array, b: jax.Array) -> jax.Array:
    """rho_bar = b tanh(rho / b) of each window ([B] -> [B]), SusACER's soft truncation
    (:func:`susacer_jax.core.losses.truncated_weights` over a one-step product). In [0, b); b for rho = inf."""
    return truncated_weights(log_rho[:, None], b)[0][:, 0]


# ---------------------------------------------------------------------------------------------------------------
# The critic's noise-carrying arguments, the temporal difference and the losses
# ---------------------------------------------------------------------------------------------------------------


def last_valid(x: jax.Array, length: jax.Array) -> jax.Array:
    """The entry k = L - 1 of each window: [B, n, ...], [B] -> [B, ...]."""
    return jax.vmap(lambda row, last: row[last])(x, length - 1)


def critic_action_first(
    action_first: jax.Array,
    mean_first: jax.Array,
    previous_action: jax.Array,
    previous_mean: jax.Array,
    p: jax.Array,
    alpha: jax.Array,
) -> jax.Array:
    """u_0 = mu(s_t) + alpha (a_{t-1} - mu(s_{t-1})) where p, else a_t (an episode's first step: its noise is
    all known, as if xi_{-1} = xi_0 / alpha). All [B, A] but p [B] bool; returns [B, A]."""
    carried = mean_first + alpha * (previous_action - previous_mean)
    return jnp.where(p[:, None], carried, action_first)


def critic_action_bootstrap(
    mean_after: jax.Array, actions: jax.Array, means: jax.Array, length: jax.Array, alpha: jax.Array
) -> jax.Array:
    """u_L = mu(s_{t+L}) + alpha (a_{t+L-1} - mu(s_{t+L-1})), the argument of the bootstrap Q(s_{t+L}, u_L).

    Args: mean_after: [B, A] mu(s_{t+L}) (of the observation step t+L-1 reached); actions, means: [B, n, A];
      length: [B]; alpha: []. Returns: [B, A].
    """
    return mean_after + alpha * (last_valid(actions, length) - last_valid(means, length))


def discounted_bootstrap(q_after: jax.Array, terminal: jax.Array, length: jax.Array, gamma: jax.Array) -> jax.Array:
    """gamma^L (1 - terminal) Q(s_{t+L}, u_L): [B] x3, [] -> [B]."""
    return gamma**length * jnp.where(terminal, 0.0, q_after)


def window_td(
    q_first: jax.Array,
    rewards: jax.Array,
    q_after: jax.Array,
    terminal: jax.Array,
    length: jax.Array,
    gamma: jax.Array,
) -> jax.Array:
    """td = -Q(s_t, u_0) + sum_{k<L} gamma^k r_{t+k} + gamma^L (1 - terminal) Q(s_{t+L}, u_L).

    Args: q_first: [B]; rewards: [B, n]; q_after: [B]; terminal: [B] bool; length: [B]; gamma: [].
    Returns: [B].
    """
    n = rewards.shape[1]
    discounted = jnp.where(valid_mask(length, n), rewards, 0.0) * gamma ** jnp.arange(n)
    return -q_first + jnp.sum(discounted, axis=1) + discounted_bootstrap(q_after, terminal, length, gamma)


def weighted_td(td: jax.Array, rho_bar: jax.Array) -> jax.Array:
    """d = td rho_bar, a constant (stop-gradient) per window: [B], [B] -> [B]."""
    return jax.lax.stop_gradient(td * rho_bar)


def window_bound_penalty(means: jax.Array, length: jax.Array, bound: float = 1.0) -> jax.Array:
    """(1/L) sum_{k<L} sum_a max(0, |mu_{k,a}| - bound)^2 per window: [B, n, A], [B] -> [B]."""
    per_step = jnp.where(valid_mask(length, means.shape[1]), bound_penalty(means, bound), 0.0)
    return jnp.sum(per_step, axis=1) / length


def actor_loss(
    log_density: jax.Array,
    d: jax.Array,
    length: jax.Array,
    means: jax.Array,
    bootstrap: jax.Array,
    rho_bar: jax.Array,
    penalty_coef: jax.Array,
) -> jax.Array:
    """-mean sg(d/L) log pi(window) + penalty_coef mean window_bound_penalty(M) - mean sg(rho_bar) bootstrap.

    The first term's gradient is (d/L) times the window's score; the released code differentiates it through the
    window's means M only (pass ``previous_mean`` to :func:`window_log_density` under stop-gradient to match). The
    last is a deterministic-policy-gradient path through u_L into mu(s_{t+L}) and mu(s_{t+L-1}).

    Args:
      log_density: [B] :func:`window_log_density` under the current actor.
      d: [B] :func:`weighted_td`; length: [B]; means: [B, n, A] the current actor's window means.
      bootstrap: [B] :func:`discounted_bootstrap` with Q(s_{t+L}, u_L) differentiable in the actor.
      rho_bar: [B] :func:`truncated_window_weight`; penalty_coef: [] beta.
    Returns: [].
    """
    score = -jnp.mean(jax.lax.stop_gradient(d / length) * log_density)
    penalty = penalty_coef * jnp.mean(window_bound_penalty(means, length))
    return score + penalty - jnp.mean(jax.lax.stop_gradient(rho_bar) * bootstrap)


def window_critic_loss(q_first: jax.Array, d: jax.Array, length: jax.Array) -> jax.Array:
    """-mean Q(s_t, u_0) sg(d/L), a semi-gradient step (:func:`susacer_jax.core.losses.critic_loss`):
    [B] x3 -> []."""
    return critic_loss(q_first, jax.lax.stop_gradient(d / length))
