"""SusACER/ACER with ``algo.actor_output_scale``: the actor's output kernel is the released code's normc kernel times
the scale (every output unit's incoming weights have norm equal to the scale), the hidden layers and the critic are
untouched, a scale of 1 is the released code's initialisation to the bit, and bad or missing values are handled."""

import jax
import numpy as np
import pytest
from conftest import TINY, compose_config
from omegaconf import OmegaConf

from susacer_jax.config import ConfigError
from susacer_jax.core.networks import Scaled, normc_init
from susacer_jax.run.plan import build_agent, make_env, plan_run


def _initial_state(*overrides):
    cfg = compose_config(*TINY, *overrides)
    plan = plan_run(cfg)
    agent = build_agent(plan, make_env(cfg, cfg.num_envs))
    return agent.init(jax.random.PRNGKey(0), plan.hyper), plan


def _layers(params):
    """{layer name: (kernel, bias)} of an MLP's parameters, in layer order."""
    layers = params["params"]["MLP_0"] if "MLP_0" in params["params"] else params["params"]
    return {name: (np.asarray(layer["kernel"]), np.asarray(layer["bias"])) for name, layer in layers.items()}


def test_the_scale_multiplies_the_normc_output_kernel_alone():
    plain, _ = _initial_state()
    small, plan = _initial_state("algo.actor_output_scale=0.01")
    assert plan.algo.actor_output_scale == 0.01
    plain_layers, small_layers = _layers(plain.actor_params), _layers(small.actor_params)
    names = sorted(plain_layers)
    output = names[-1]
    for name in names[:-1]:  # same keys, so the hidden layers are the same draws
        np.testing.assert_array_equal(small_layers[name][0], plain_layers[name][0])
    np.testing.assert_allclose(small_layers[output][0], 0.01 * plain_layers[output][0], rtol=1e-6)
    # normc: each output unit's incoming weights have unit norm, so here norm 0.01; biases start at zero
    np.testing.assert_allclose(np.linalg.norm(small_layers[output][0], axis=0), 0.01, rtol=1e-5)
    np.testing.assert_array_equal(small_layers[output][1], 0.0)
    for before, after in zip(jax.tree.leaves(plain.critic_params), jax.tree.leaves(small.critic_params), strict=True):
        np.testing.assert_array_equal(before, after)


def test_a_scale_of_one_is_normc_to_the_bit_and_equal_settings_give_equal_initialisers():
    key = jax.random.PRNGKey(3)
    np.testing.assert_array_equal(Scaled(normc_init, 1.0)(key, (64, 3)), normc_init(key, (64, 3)))
    assert Scaled(normc_init, 0.1) == Scaled(normc_init, 0.1)
    assert hash(Scaled(normc_init, 0.1)) == hash(Scaled(normc_init, 0.1))


@pytest.mark.parametrize("value, message", [
    ("0", r"^algo.actor_output_scale=0 must be > 0$"),
    ("-0.1", r"^algo.actor_output_scale=-0.1 must be > 0$"),
    ("small", r"^algo.actor_output_scale='small' must be a number$"),
])
def test_a_bad_scale_names_the_field(value, message):
    with pytest.raises(ConfigError, match=message):
        plan_run(compose_config(*TINY, f"algo.actor_output_scale={value}"))


def test_an_older_config_runs_with_the_released_codes_initialisation():
    cfg = compose_config(*TINY)
    OmegaConf.set_struct(cfg, False)
    del cfg.algo["actor_output_scale"]  # a run folder's config.yaml from before the option
    assert plan_run(cfg).algo.actor_output_scale == 1.0
