# @package _global_
# Tuning the embedded SusACER defaults, seventh step (docs/tuning.md): the trajectory length n (also the hold limit
# L_max) at hopper's tuned discount. The settings are step 5's best point (tune_steps: normalisation on, 1/16 updates
# per env step, 8e5 env steps, 3 seeds; gamma 0.997), whose points (results/tuning/hopper-gamma, n 4) are the
# control. n fixes the shape of every sampled window, so each value is its own program:
#   python -m susacer_jax.train -m +sweep=tune_window env=hopper algo.n=2 hydra.sweep.dir=results/tuning/hopper-n2
#   python -m susacer_jax.train -m +sweep=tune_window env=hopper algo.n=8 hydra.sweep.dir=results/tuning/hopper-n8
#   python -m susacer_jax.report results/tuning --out /tmp/tuning
defaults:
  - tune_steps

algo:
  gamma: 0.997
