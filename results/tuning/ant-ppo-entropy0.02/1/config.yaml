env:
  name: ant
  backend: spring
  episode_length: 1000
  time_scale: 1
algo:
  name: ppo
  horizon: 32
  minibatch_size: 256
  epochs: 10
  lr: 0.0003
  lr_schedule: linear
  clip: 0.2
  gae_lambda: 0.95
  gamma: 0.99
  target_kl: 0.02
  value_clip: null
  value_clip_mode: loss
  value_coef: 0.5
  entropy_coef: 0.02
  max_grad_norm: 0.5
  normalize_obs: true
  init_log_std: 0.0
  adam_eps: 1.0e-05
  hidden_sizes:
  - 64
  - 64
  activation: tanh
logger:
  progress: true
  tensorboard: true
checkpoint:
  every: 1
  keep: 1
  replay: true
  stop_after: null
num_envs: 64
total_timesteps: 6000000
seed: 0
resume: null
eval:
  interval: 250000
  episodes: 5
keep_in_seconds:
  budget: true
  schedule: true
  horizon: true
  updates: true
sweep:
  max_parallel: null
