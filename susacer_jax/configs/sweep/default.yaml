# @package _global_
# Settings of a sweep itself (not of a run; ignored when grouping sweep points into programs).
# Select with `+sweep=default` (or put `- sweep: default` in config.yaml's defaults).
sweep:
  # At most this many points per vectorised piece (memory: each point holds its own replay buffer and envs).
  # null: all points of a program at once. Pieces are equal in size, so a program compiles once.
  max_parallel: null
  # true: continue this sweep in the same hydra.sweep.dir (after checkpoint.stop_after, a kill or with a larger
  # total_timesteps): finished pieces are skipped, the others go on from their checkpoints as one program.
  resume: false
