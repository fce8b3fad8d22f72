# @package _global_
# Tuning the embedded SusACER defaults, eighth step (docs/tuning.md): the hidden layers' activation. The settings are
# step 7's (tune_window: normalisation on, 1/16 updates per env step, 8e5 env steps, 3 seeds, gamma 0.997, n 4),
# whose control is step 5's gamma 0.997 points (results/tuning/hopper-gamma, tanh). ReLU is what Brax's SAC and PPO
# use; the released SusACER code uses tanh. The activation fixes the program, so each value is its own program:
#   python -m susacer_jax.train -m +sweep=tune_layers env=hopper algo.activation=relu \
#       hydra.sweep.dir=results/tuning/hopper-relu
#   python -m susacer_jax.report results/tuning --out /tmp/tuning
defaults:
  - tune_window
