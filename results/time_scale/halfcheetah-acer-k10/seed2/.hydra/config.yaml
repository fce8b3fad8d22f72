env:
  name: halfcheetah
  backend: null
  episode_length: 1000
  time_scale: 10
algo:
  name: acer
  e0: 1.0
  te: 0
  'n': 4
  batch_size: 256
  buffer_size: 200000
  learning_starts: 10000
  updates_per_step: 0.25
  actor_lr: 0.0001
  critic_lr: 0.0003
  lr_schedule: constant
  sigma0: 0.4
  scale_std: true
  b: 3.0
  gamma: 0.99
  bound_penalty: 0.1
  normalize_obs: false
  actor_output_scale: 1.0
  hidden_sizes:
  - 256
  - 256
  activation: tanh
  adam_eps: 1.0e-07
logger:
  progress: false
  tensorboard: true
checkpoint:
  every: 1
  keep: 1
  replay: true
  stop_after: null
num_envs: 4
total_timesteps: 200000
seed: 2
resume: null
eval:
  interval: 20000
  episodes: 5
keep_in_seconds:
  budget: true
  schedule: true
  horizon: true
  updates: true
