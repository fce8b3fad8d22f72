"""Actor and critic networks: MLPs as in the authors' released code (256-256, tanh, "normc" initialisation).

The released code (`released_code.md` §5) initialises every layer, output layers included, with a standard-normal
kernel whose incoming weight vector for each output unit is rescaled to unit L2 norm, and zero biases.
PPO uses Stable-Baselines3's initialisation instead (``init_scheme="orthogonal"``): orthogonal kernels with gain
sqrt(2) in the hidden layers and ``output_gain`` at the output (SB3: 0.01 for the policy mean, 1 for the value).
"""

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

ACTIVATIONS = {"tanh": nn.tanh, "relu": nn.relu, "elu": nn.elu, "silu": nn.silu}


def normc_init(key: jax.Array, shape: Sequence[int], dtype=jnp.float32) -> jax.Array:
    """Standard-normal kernel [fan_in, fan_out] with every output unit's incoming weights scaled to unit norm."""
    kernel = jax.random.normal(key, shape, dtype)
    return kernel / jnp.sqrt(jnp.sum(kernel**2, axis=0, keepdims=True))


class MLP(nn.Module):
    """obs [..., obs_dim] -> [..., output_size]; hidden layers with ``activation``, a linear output layer."""

    hidden_sizes: Sequence[int]
    output_size: int
    activation: str = "tanh"
    init_scheme: str = "normc"  # or "orthogonal"
    output_gain: float = 1.0  # orthogonal init only

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        act = ACTIVATIONS[self.activation]
        if self.init_scheme == "orthogonal":
            hidden_init, output_init = nn.initializers.orthogonal(2**0.5), nn.initializers.orthogonal(self.output_gain)
        else:
            hidden_init = output_init = normc_init
        for size in self.hidden_sizes:
            x = act(nn.Dense(size, kernel_init=hidden_init)(x))
        return nn.Dense(self.output_size, kernel_init=output_init)(x)


class Critic(nn.Module):
    """State value V(s): obs [..., obs_dim] -> [...]."""

    hidden_sizes: Sequence[int]
    activation: str = "tanh"
    init_scheme: str = "normc"

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return MLP(self.hidden_sizes, 1, self.activation, self.init_scheme)(obs)[..., 0]
