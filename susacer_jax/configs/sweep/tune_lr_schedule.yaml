# @package _global_
# Tuning the embedded SusACER defaults, ninth step (docs/tuning.md): do late evaluations swing less when both step
# sizes decay linearly over the run (algo.lr_schedule=linear, from the default 1e-4 / 3e-4 to 1 / C of them)?
# Step 2's settings (tune_steps: normalisation on, 1/16 updates per env step, 8e5 env steps, 3 seeds); the controls
# (constant step sizes) are step 6's gamma 0.99 points on ant (results/tuning/ant-gamma) and step 5's gamma 0.997
# points on hopper (results/tuning/hopper-gamma):
#   python -m susacer_jax.train -m +sweep=tune_lr_schedule env=ant hydra.sweep.dir=results/tuning/ant-lr-linear
#   python -m susacer_jax.train -m +sweep=tune_lr_schedule env=hopper algo.gamma=0.997 \
#       hydra.sweep.dir=results/tuning/hopper-lr-linear
#   python -m susacer_jax.report results/tuning/ant-lr-linear results/tuning/ant-gamma --out /tmp/tuning
defaults:
  - tune_steps

algo:
  lr_schedule: linear
