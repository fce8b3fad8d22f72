# @package _global_
# The paper's protocol on PyBullet hopper (docs/algorithm.md): one environment, one gradient
# step per environment step, 3e6 steps, evaluation every 3e4 steps with 5 mean-action episodes.
# The algorithm's own paper settings come from susacer_jax/configs/protocol/paper_hopper_<algo>.yaml (merged into algo):
# algo=susacer (default) takes the paper's best schedule for this env (its ablation table); algo=acer gives the
# ACER row.
defaults:
  - override /env: hopper
  - override /tuned@algo: null   # a fixed protocol: no per-env tuned defaults

env:
  backend: pybullet
  episode_length: 1000

num_envs: 1
total_timesteps: 3000000
eval:
  interval: 30000
  episodes: 5

hydra:
  run:
    dir: runs/paper_hopper-${algo.name}/seed${seed}_${now:%Y-%m-%d_%H-%M-%S}
