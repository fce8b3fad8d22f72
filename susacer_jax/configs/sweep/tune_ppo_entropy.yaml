# @package _global_
# Tuning PPO on ant, second step (docs/tuning.md, "PPO"): at its defaults (linear annealing, target KL 0.02) the
# late evaluations of an ant run still dip, when one of the five mean-action episodes ends early. Does an entropy
# bonus (Brax's published ant settings use 1e-2) keep the policy broader and its mean action steadier? The
# coefficient is a number, so the control (0) and 0.01 run as one vectorised program of 6 points:
#   python -m susacer_jax.train -m +sweep=tune_ppo_entropy env=ant algo=ppo num_envs=64 total_timesteps=6000000 \
#       eval.interval=250000 hydra.sweep.dir=results/tuning/ant-ppo-entropy
#   python -m susacer_jax.report results/tuning/ant-ppo-entropy --out /tmp/tuning
# A larger bonus, with 0.01 (the ant setting) as the control in a program of the same width (the command line's
# grid takes precedence over the file's):
#   python -m susacer_jax.train -m +sweep=tune_ppo_entropy env=ant algo=ppo num_envs=64 total_timesteps=6000000 \
#       eval.interval=250000 algo.entropy_coef=0.01,0.02 hydra.sweep.dir=results/tuning/ant-ppo-entropy0.02
defaults:
  - default
  - override /tuned@algo: null   # tuning starts from susacer_jax/configs/algo/, so its stored runs reproduce
  - override /hydra/launcher: vectorized

checkpoint:
  keep: 1                 # a point's folder holds one checkpoint (for resuming an interrupted sweep)

hydra:
  sweeper:
    params:
      seed: 0,1,2
      algo.entropy_coef: 0.0,0.01
