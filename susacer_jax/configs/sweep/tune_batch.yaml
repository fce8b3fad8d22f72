# @package _global_
# Tuning the embedded SusACER defaults, twelfth step (docs/tuning.md): the minibatch size on hopper (algo.batch_size,
# 256 embedded, the paper's). Step 9's settings (tune_lr_schedule at hopper's gamma 0.997, 8e5 env steps, 3 seeds)
# at the same number of gradient steps, so a point's cost per update scales with its batch; step 9's linear points
# (results/tuning/hopper-lr-linear, batch 256, a program of the same 3 points) are the control. The batch is a
# shape, so each size is its own program:
#   python -m susacer_jax.train -m +sweep=tune_batch env=hopper algo.gamma=0.997 algo.batch_size=128 \
#       hydra.sweep.dir=results/tuning/hopper-batch128
#   python -m susacer_jax.train -m +sweep=tune_batch env=hopper algo.gamma=0.997 algo.batch_size=512 \
#       hydra.sweep.dir=results/tuning/hopper-batch512
# Twice the batch at half the gradient steps, so the samples drawn per env step (and about the cost) are the
# control's:
#   python -m susacer_jax.train -m +sweep=tune_batch env=hopper algo.gamma=0.997 algo.batch_size=512 \
#       algo.updates_per_step=0.03125 hydra.sweep.dir=results/tuning/hopper-batch512-ups0.03125
defaults:
  - tune_lr_schedule
