# @package _global_
# Tuning the embedded SusACER defaults, sixth step (docs/tuning.md): does hopper's discount carry over to ant? Step
# 2's settings (tune_steps: normalisation on, 1/16 updates per env step, 8e5 env steps, 3 seeds), gamma 0.997
# (hopper's tuned value) against 0.99 (the embedded default) as one vectorised program of 6 points; ant has no
# control at these settings yet, so 0.99 runs beside it:
#   python -m susacer_jax.train -m +sweep=tune_discount_ant env=ant hydra.sweep.dir=results/tuning/ant-gamma
#   python -m susacer_jax.report results/tuning/ant-gamma --out /tmp/tuning
defaults:
  - tune_steps

hydra:
  sweeper:
    params:
      algo.gamma: 0.99,0.997
