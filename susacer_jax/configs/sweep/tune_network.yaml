# @package _global_
# Tuning the embedded SusACER defaults, fourth step (docs/tuning.md): the actor's initial output layer. The settings
# are step 2's (tune_steps: normalisation on, 1/16 updates per env step, 8e5 env steps, 3 seeds). The released
# code's normc output kernel (scale 1) starts the mean actions at order 1, and the untrained Brax hopper falls within
# 15-65 steps; a small scale starts them near the zero action, as PPO's 0.01 output gain does. The scale fixes the
# initial parameters, not an array of the train state, so each value would be its own program; 0.01 moved nothing
# (docs/tuning.md), so no value in between is swept. Step 1's normalised 1/16 points
# (results/tuning/hopper-ups0.0625) are the control at scale 1:
#   python -m susacer_jax.train -m +sweep=tune_network env=hopper hydra.sweep.dir=results/tuning/hopper-output-scale
#   python -m susacer_jax.report results/tuning --out /tmp/tuning
defaults:
  - tune_steps

hydra:
  sweeper:
    params:
      algo.actor_output_scale: 0.01
