env:
  name: halfcheetah
  backend: pybullet
  episode_length: 1000
  time_scale: 1
algo:
  name: susacer
  e0: 4
  te: 300000
  'n': 4
  batch_size: 256
  buffer_size: 1000000
  learning_starts: 10000
  updates_per_step: 1.0
  actor_lr: 3.0e-05
  critic_lr: 0.0001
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
  stop_after: 9000
  dir: /root/.cache/susacer_jax/checkpoints/halfcheetah_verdict/halfcheetah-susacer/seed6
num_envs: 1
total_timesteps: 1000000
seed: 6
resume: /work/main/results/halfcheetah_verdict/halfcheetah-susacer/seed6
eval:
  interval: 10000
  episodes: 5
keep_in_seconds:
  budget: true
  schedule: true
  horizon: true
  updates: true
