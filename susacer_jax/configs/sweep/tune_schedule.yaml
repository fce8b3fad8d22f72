# @package _global_
# Tuning the embedded SusACER defaults, third step (docs/tuning.md): the sustain schedule. The settings are step 2's
# (tune_steps: normalisation on, 1/16 updates per env step, 8e5 env steps, 3 seeds). The default T_E of 3e4 env steps
# is under 4% of such a run, so its sustain is over before the first evaluation. This step holds the sustain for
# 3e5 steps, as the paper's Hopper and HalfCheetah do (there 10% of 3e6), and sets it against E_0 = 1. E_0 = 1 is
# plain ACER in the same program: every step's action is new. Step 1's normalised 1/16 points
# (results/tuning/hopper-ups0.0625, E_0 4, T_E 3e4) are the control. E_0 and T_E are numbers, so the grid is one
# vectorised program:
#   python -m susacer_jax.train -m +sweep=tune_schedule env=hopper hydra.sweep.dir=results/tuning/hopper-te3e5
#   python -m susacer_jax.report results/tuning --out /tmp/tuning
defaults:
  - tune_steps

algo:
  te: 300000

hydra:
  sweeper:
    params:
      algo.e0: 1,4
