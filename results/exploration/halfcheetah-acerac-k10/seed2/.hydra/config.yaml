env:
  name: ant
  backend: null
  episode_length: 1000
  time_scale: 1
algo:
  name: susacer
  e0: 4.0
  te: 30000
  'n': 4
  batch_size: 256
  buffer_size: 1000000
  learning_starts: 10000
  updates_per_step: 0.0625
  actor_lr: 0.0001
  critic_lr: 0.0003
  lr_schedule: linear
  sigma0: 0.4
  scale_std: true
  b: 3.0
  gamma: 0.99
  bound_penalty: 0.1
  normalize_obs: true
  actor_output_scale: 1.0
  hidden_sizes:
  - 256
  - 256
  activation: tanh
  adam_eps: 1.0e-07
  schedule: linear
  schedule_clock: total
  arms:
  - 1
  - 2
  - 4
  - 8
  arms_te: 0
  bandit_window: 16
  bandit_floor: 0.1
logger:
  progress: false
  tensorboard: true
checkpoint:
  every: 1
  keep: 1
  replay: true
  stop_after: null
  dir: /root/.cache/susacer_jax/checkpoints/exploration/halfcheetah-acerac-k10/seed2
num_envs: 64
total_timesteps: 200000
seed: 0
resume: /work/main/results/exploration/halfcheetah-acerac-k10/seed2
eval:
  interval: 30000
  episodes: 5
keep_in_seconds:
  budget: true
  schedule: true
  horizon: true
  updates: true
