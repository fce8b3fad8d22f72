env:
  name: hopper
  backend: pybullet
  episode_length: 1000
  time_scale: 1
algo:
  name: sussac
  e0: 2
  te: 300000
  schedule_clock: total
  hold_limit: 4
  batch_size: 256
  buffer_size: 1000000
  learning_starts: 10000
  updates_per_step: 1.0
  actor_lr: 0.0003
  critic_lr: 0.0003
  alpha_lr: 0.0003
  init_alpha: 1.0
  target_entropy: null
  tau: 0.005
  gamma: 0.99
  reward_scale: 0.03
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
  stop_after: 8700
  dir: /root/.cache/susacer_jax/checkpoints/exploration/hopper-sussac/seed2
num_envs: 1
total_timesteps: 100000
seed: 2
resume: null
eval:
  interval: 10000
  episodes: 5
keep_in_seconds:
  budget: true
  schedule: true
  horizon: true
  updates: true
