# @package _global_
# Tuning the embedded SusACER defaults, tenth step (docs/tuning.md): the budget. On both cores the first command's
# 1e6 env steps end after about 6 of its promised 15 minutes; does the same run at 2e6 env steps (the linear step
# sizes then decay over 2e6) use the rest well? Step 9's settings (tune_lr_schedule); its 8e5-step points, which ran
# in programs of the same 3 points, are the controls (results/tuning/ant-lr-linear, results/tuning/hopper-lr-linear):
#   python -m susacer_jax.train -m +sweep=tune_budget env=hopper algo.gamma=0.997 \
#       hydra.sweep.dir=results/tuning/hopper-budget2e6
#   python -m susacer_jax.train -m +sweep=tune_budget env=ant hydra.sweep.dir=results/tuning/ant-budget2e6
defaults:
  - tune_lr_schedule

total_timesteps: 2000000
