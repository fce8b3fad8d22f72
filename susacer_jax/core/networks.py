"""Actor and critic networks: MLPs as in the authors' released code (256-256, tanh, "normc" initialisation).

The authors' released code initialises every layer, output layers included, with a standard-normal kernel whose
incoming weight vector for each output unit is rescaled to unit L2 norm, and zero biases (docs/algorithm.md,
"Choices where the paper is silent or the released code differs").
SusACER's actor can scale its output layer's normc kernel down (``Scaled``, ``algo.actor_output_scale``): with the
unit norm its first mean actions are of order 1, while a small scale starts it near the zero action, as PPO does.
PPO uses Stable-Baselines3's initialisation instead (``kernel_init``/``output_init``): orthogonal kernels with gain
sqrt(2) in the hidden layers and a gain of 0.01 (policy mean) or 1 (value) at the output.
"""

import dataclasses
from collections.abc import Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

ACTIVATIONS = {"tanh": nn.tanh, "relu": nn.relu, "elu": nn.elu, "silu": nn.silu}


def normc_init(key: jax.Array, shape: Sequence[int], dtype=jnp.float32) -> jax.Array:
    """Standard-normal kernel [fan_in, fan_out] with every output unit's incoming weights scaled to unit norm."""
    kernel = jax.random.normal(key, shape, dtype)
    return kernel / jnp.sqrt(jnp.sum(kernel**2, axis=0, keepdims=True))


@dataclasses.dataclass(frozen=True)
class Scaled:
    """The initialiser ``init`` with its kernels multiplied by ``scale`` (a scale of 1 gives ``init``'s numbers).
    A frozen dataclass rather than a closure: two equal settings give equal (and equally hashed) networks."""

    init: Callable
    scale: float

    def __call__(self, key: jax.Array, shape: Sequence[int], dtype=jnp.float32) -> jax.Array:
        return self.scale * self.init(key, shape, dtype)


class MLP(nn.Module):
    """obs [..., obs_dim] -> [..., output_size]; hidden layers with ``activation``, a linear output layer."""

    hidden_sizes: Sequence[int]
    output_size: int
    activation: str = "tanh"
    kernel_init: Callable = normc_init
    output_init: Callable | None = None  # the output layer's kernel initialiser; None: kernel_init

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        act = ACTIVATIONS[self.activation]
        for size in self.hidden_sizes:
            x = act(nn.Dense(size, kernel_init=self.kernel_init)(x))
        return nn.Dense(self.output_size, kernel_init=self.output_init or self.kernel_init)(x)


class Critic(nn.Module):
    """State value V(s): obs [..., obs_dim] -> [...]."""

    hidden_sizes: Sequence[int]
    activation: str = "tanh"
    kernel_init: Callable = normc_init
    output_init: Callable | None = None

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return MLP(self.hidden_sizes, 1, self.activation, self.kernel_init, self.output_init)(obs)[..., 0]



class ActionCritic(nn.Module):
    """ACERAC's action value Q(s, u): (obs [..., obs_dim], u [..., action_dim]) -> [...], one MLP on the
    concatenation [s, u] with normc kernels, as the authors' released code builds it."""

    hidden_sizes: Sequence[int]
    activation: str = "tanh"

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        return MLP(self.hidden_sizes, 1, self.activation)(jnp.concatenate([obs, action], axis=-1))[..., 0]

# SAC's networks use Flax's LeCun-uniform kernels and zero biases (as Brax's SAC networks do), not normc.
LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0  # std in [0.0067, 7.4]: bounded log-densities in float32


class GaussianActor(nn.Module):
    """SAC's actor: obs [..., obs_dim] -> (mean [..., action_size], log_std [..., action_size]) of the Gaussian
    before the tanh squashing; log_std is clipped to [LOG_STD_MIN, LOG_STD_MAX]."""

    hidden_sizes: Sequence[int]
    action_size: int
    activation: str = "relu"

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        out = MLP(self.hidden_sizes, 2 * self.action_size, self.activation, nn.initializers.lecun_uniform())(obs)
        mean, log_std = jnp.split(out, 2, axis=-1)
        return mean, jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)


class TwinQ(nn.Module):
    """SAC's twin critics: (obs [..., obs_dim], action [..., action_dim]) -> Q [..., 2], two independent MLPs."""

    hidden_sizes: Sequence[int]
    activation: str = "relu"

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        x = jnp.concatenate([obs, action], axis=-1)
        heads = [MLP(self.hidden_sizes, 1, self.activation, nn.initializers.lecun_uniform())(x) for _ in range(2)]
        return jnp.concatenate(heads, axis=-1)
