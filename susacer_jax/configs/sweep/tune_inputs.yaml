# @package _global_
# Tuning the embedded SusACER defaults, first step: observation normalisation, 3 seeds, as one vectorised job at
# one replay ratio. Run once per ratio, each with the same number of gradient steps (about the same wall time),
# into its own results folder, and compare with the report (docs/tuning.md):
#   python -m susacer_jax.train -m +sweep=tune_inputs env=hopper algo.updates_per_step=0.0625 \
#       total_timesteps=800000 hydra.sweep.dir=results/tuning/hopper-ups0.0625
#   python -m susacer_jax.train -m +sweep=tune_inputs env=hopper algo.updates_per_step=0.25 \
#       total_timesteps=200000 hydra.sweep.dir=results/tuning/hopper-ups0.25
#   python -m susacer_jax.report results/tuning --out /tmp/tuning
defaults:
  - default
  - override /tuned@algo: null   # tuning starts from susacer_jax/configs/algo/, so its stored runs reproduce
  - override /hydra/launcher: vectorized

checkpoint:
  keep: 1                 # a sweep point's folder holds one checkpoint (for resuming an interrupted sweep)

hydra:
  sweeper:
    params:
      algo.normalize_obs: false,true
      seed: 0,1,2
