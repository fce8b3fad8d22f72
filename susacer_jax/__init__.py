"""susacer_jax: SusACER (ACER with sustained actions) and its baselines in JAX."""

__version__ = "0.1.0"
