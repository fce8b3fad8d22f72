env:
  name: halfcheetah
  backend: spring
  episode_length: 1000
  time_scale: 10
algo:
  name: acerac
  'n': 2
  alpha: 0.5
  sigma: 0.4
  b: 2.0
  bound_penalty: 0.1
  gamma: 0.99
  actor_lr: 1.0e-05
  critic_lr: 0.0001
  batch_size: 256
  buffer_size: 200000
  learning_starts: 10000
  updates_per_step: 0.25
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
  dir: /root/.cache/susacer_jax/checkpoints/exploration/halfcheetah-acerac-k10/seed2
num_envs: 4
total_timesteps: 200000
seed: 2
resume: /work/main/results/exploration/halfcheetah-acerac-k10/seed2
eval:
  interval: 20000
  episodes: 5
keep_in_seconds:
  budget: true
  schedule: true
  horizon: true
  updates: true
