env:
  name: halfcheetah
  backend: null
  episode_length: 1000
  time_scale: 1
algo:
  name: sussac
  e0: 4
  te: 100000
  schedule_clock: total
  hold_limit: 4
  batch_size: 256
  buffer_size: 200000
  learning_starts: 10000
  updates_per_step: 0.25
  actor_lr: 0.0003
  critic_lr: 0.0003
  alpha_lr: 0.0003
  init_alpha: 1.0
  target_entropy: null
  tau: 0.005
  gamma: 0.99
  reward_scale: 1.0
  hidden_sizes:
  - 256
  - 256
  activation: relu
  adam_eps: 1.0e-08
  noise_beta: 0
  noise_length: null
  noise_fmin: 0.0
logger:
  progress: false
  tensorboard: true
checkpoint:
  every: 1
  keep: 1
  replay: true
  stop_after: null
  dir: null
num_envs: 4
total_timesteps: 200000
seed: 0
resume: null
eval:
  interval: 20000
  episodes: 5
keep_in_seconds:
  budget: true
  schedule: true
  horizon: true
  updates: true
