# @package _global_
# Brax hopper (the default backend, spring) for the time-scale campaign (susacer_jax/configs/campaign/time_scale.yaml): the same
# run at env.time_scale = 1, 3, 10 (docs/algorithm.md, "Finer control"). 4 envs and 1/4 update per env step (one
# update per vector step at k = 1), so that at k = 3 and 10 the update cadence of keep_in_seconds.updates stays
# whole (one update per 3 or 10 vector steps). Budgets and intervals count steps of the env's own control step.
# algo=susacer takes protocol/fine_hopper_susacer.yaml.
defaults:
  - override /env: hopper
  - override /tuned@algo: null   # a fixed protocol: no per-env tuned defaults

num_envs: 4
total_timesteps: 200000
eval:
  interval: 20000
  episodes: 5
algo:
  updates_per_step: 0.25
  buffer_size: 200000   # the whole run (k times as many env steps at env.time_scale = k): no checkpoint of unused rows

hydra:
  run:
    dir: runs/fine_hopper-${algo.name}/k${env.time_scale}-seed${seed}_${now:%Y-%m-%d_%H-%M-%S}
