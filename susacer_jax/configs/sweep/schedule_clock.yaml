# @package _global_
# Which clock carries the paper's schedule from one env to 64 (docs/tuning.md, "The schedule's clock"): the flagship
# SusACER (its tuned settings, E_0 4, T_E 3e4) at one env and one update per env step, as the paper ran it, where
# env steps, env steps per env and updates are one clock (up to learning_starts). Its total_timesteps, 1.35e5, gives
# it the flagship's 2e6-step run's 1.25e5 updates, so that both step sizes fall linearly over as many updates.
# Its curves are read beside the flagship's own (64 envs, 1/16 update per env step) on each clock:
#   python -m susacer_jax.train -m +sweep=schedule_clock env=hopper hydra.sweep.dir=results/schedule_clock/hopper-one_env
#   python -m susacer_jax.report results/schedule_clock results/tuning/hopper-budget2e6 --x updates --out /tmp/clock
#   (and --x per_env, --x steps)
defaults:
  - default
  - override /hydra/launcher: vectorized

num_envs: 1
total_timesteps: 135000
eval:
  interval: 2500
algo:
  updates_per_step: 1.0

hydra:
  sweeper:
    params:
      seed: 0,1,2
