# @package _global_
# Tuning PPO's embedded defaults so that a run keeps what it learns (docs/tuning.md): a constant or linearly
# annealed learning rate, with and without a target-KL stop, 3 seeds each, on Brax ant at the README's budget.
# The points differ in their program (the schedule, the early stop), so they run one after another:
#   python -m susacer_jax.train -m +sweep=tune_ppo env=ant algo=ppo num_envs=64 total_timesteps=6000000 \
#       eval.interval=250000 hydra.sweep.dir=results/tuning/ant-ppo
#   python -m susacer_jax.report results/tuning/ant-ppo --out /tmp/tuning
defaults:
  - default
  - override /tuned@algo: null   # tuning starts from susacer_jax/configs/algo/, so its stored runs reproduce

checkpoint:
  keep: 1                 # a point's folder holds one checkpoint (for resuming an interrupted sweep)

hydra:
  sweeper:
    params:
      seed: 0,1,2
      algo.lr_schedule: constant,linear
      algo.target_kl: null,0.02
