# @package _global_
# The paper's protocol on PyBullet ant (shared/reference/paper_hyperparameters.md): one environment, one gradient
# step per environment step, 3e6 steps, evaluation every 3e4 steps with 5 mean-action episodes.
# algo=susacer (default) uses the paper's best schedule for this env (its ablation table); algo=acer gives the ACER row.
defaults:
  - override /env: ant

env:
  backend: pybullet
  episode_length: 1000

schedule:
  e0: 4
  te: 30000

num_envs: 1
total_timesteps: 3000000
eval:
  interval: 30000
  episodes: 5

algo:
  n: 4
  batch_size: 256
  buffer_size: 1000000
  learning_starts: 10000
  updates_per_step: 1.0
  actor_lr: 3.0e-5
  critic_lr: 1.0e-4
  sigma0: 0.4
  b: 3.0
  gamma: 0.99
  bound_penalty: 0.1
  hidden_sizes: [256, 256]
  activation: tanh

hydra:
  run:
    dir: runs/paper_ant-${algo.name}/seed${seed}_${now:%Y-%m-%d_%H-%M-%S}
