# @package _global_
# Tuning the embedded SusACER defaults, eleventh step (docs/tuning.md): the exploration noise on hopper. Its tuned
# runs mostly learn to stand; does a smaller or larger action std (algo.sigma0, 0.4 embedded; sigma_t = sigma0 /
# sqrt(min(E_t, n))) let them hop? Step 9's settings (tune_lr_schedule at hopper's gamma 0.997, 8e5 env steps, 3
# seeds), one program of 3 seeds per value; step 9's linear points (results/tuning/hopper-lr-linear, sigma0 0.4, a
# program of the same 3 points) are the control:
#   python -m susacer_jax.train -m +sweep=tune_noise env=hopper algo.gamma=0.997 algo.sigma0=0.2 \
#       hydra.sweep.dir=results/tuning/hopper-sigma0.2
#   python -m susacer_jax.train -m +sweep=tune_noise env=hopper algo.gamma=0.997 algo.sigma0=0.8 \
#       hydra.sweep.dir=results/tuning/hopper-sigma0.8
defaults:
  - tune_lr_schedule
