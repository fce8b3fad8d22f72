# @package _global_
# Tuning the embedded SusACER defaults, fifth step (docs/tuning.md): the discount. The settings are step 2's
# (tune_steps: normalisation on, 1/16 updates per env step, 8e5 env steps, 3 seeds). Every hopper point so far lunges
# forward and falls after 135-200 steps; with gamma 0.99 a fall 150 steps ahead weighs 0.99^150 = 0.22, while Brax's
# published hopper settings (its SAC) discount by 0.997, where the same fall weighs 0.64. gamma is a number, so the
# grid is one vectorised program; step 1's normalised 1/16 points (results/tuning/hopper-ups0.0625, gamma 0.99) are
# the control:
#   python -m susacer_jax.train -m +sweep=tune_discount env=hopper hydra.sweep.dir=results/tuning/hopper-gamma
#   python -m susacer_jax.report results/tuning --out /tmp/tuning
defaults:
  - tune_steps

hydra:
  sweeper:
    params:
      algo.gamma: 0.995,0.997
