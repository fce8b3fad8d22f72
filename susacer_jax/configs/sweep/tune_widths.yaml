# @package _global_
# Tuning the embedded SusACER defaults, thirteenth step (docs/tuning.md): the hidden layers' widths on hopper
# (algo.hidden_sizes, [256, 256] embedded, the paper's and the released code's, for the actor and the critic alike).
# Step 9's settings (tune_lr_schedule at hopper's gamma 0.997, 8e5 env steps, 3 seeds); step 9's linear points
# (results/tuning/hopper-lr-linear, [256, 256], a program of the same 3 points) are the control. [400, 300] are the
# widths of TD3's and DDPG's MuJoCo networks (Fujimoto et al., 2018), about 1.8 times the hidden layers' work. The
# widths are shapes, so each value is its own program; another is a command-line override (quote the brackets):
#   python -m susacer_jax.train -m +sweep=tune_widths env=hopper algo.gamma=0.997 \
#       hydra.sweep.dir=results/tuning/hopper-widths400-300
#   python -m susacer_jax.train -m +sweep=tune_widths env=hopper algo.gamma=0.997 'algo.hidden_sizes=[64,64]' \
#       hydra.sweep.dir=results/tuning/hopper-widths64-64
defaults:
  - tune_lr_schedule

algo:
  hidden_sizes: [400, 300]
