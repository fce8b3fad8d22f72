# @package _global_
# The paper's ablation grid (E_0 x T_E, 3 seeds) as one vectorised multirun per env:
#   python -m susacer_jax.train -m +sweep=ablation env=hopper
#   python -m susacer_jax.report --ablation multirun/<date>      # the E_0 x T_E table beside the paper's
# Add seeds or change the grid on the command line as usual (e.g. seed=0,1,2,3,4).
defaults:
  - default
  - override /hydra/launcher: vectorized

hydra:
  sweeper:
    params:
      algo.e0: 2,4,8
      algo.te: 30000,100000,300000
      seed: 0,1,2
