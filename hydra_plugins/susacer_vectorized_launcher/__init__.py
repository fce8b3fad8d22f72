"""Hydra launcher ``hydra/launcher=vectorized``: a multirun of susacer_jax as vmapped programs (susacer_jax.sweep)."""
