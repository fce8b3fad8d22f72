# The paper's protocol at reduced budgets, on the paper's own PyBullet suite (docs/results.md).
# Every run: one environment, one update per env step, the paper's hyperparameters and each env's best sustain
# schedule (susacer_jax/configs/experiment/paper_<env>.yaml, susacer_jax/configs/protocol/paper_<env>_<algo>.yaml); evaluation every 1e4
# env steps with 5 mean-action episodes. Grids in order of priority; a point named twice is one run, extended.
#   python -m susacer_jax.campaign paper_reduced --stop-after 2h     # advance it; call again to continue
#   python -m susacer_jax.campaign paper_reduced --status
#   python -m susacer_jax.report results/paper_reduced               # tables, curves, docs/results.md
root: results/paper_reduced
workers: null             # runs at once; null: one per core, each pinned to its core (docs/benchmarks.md)
stop_after: null          # a duration (2h, 90m): stop cleanly at each run's next checkpoint after it
finish_runs: false        # true: after stop_after start no run, but let the running ones reach their target
keep_checkpoints: false   # a finished run keeps none; a partial one keeps its newest (never committed)
overrides: [eval.interval=10000, eval.episodes=5]
grids:
  # 1. SusACER against ACER on the four tasks, 1e5 env steps.
  - experiments: [paper_hopper, paper_halfcheetah, paper_walker2d, paper_ant]
    algos: [susacer, acer]
    seeds: [0, 1, 2]
    budget: 100000
  # 2. HalfCheetah and Hopper extended to 3e5 steps (HalfCheetah's sustain lasts 3e5 steps).
  - experiments: [paper_halfcheetah, paper_hopper]
    algos: [susacer, acer]
    seeds: [0, 1, 2]
    budget: 300000
  # 3. SAC and PPO at the paper's settings on Hopper.
  - experiments: [paper_hopper]
    algos: [sac, ppo]
    seeds: [0, 1, 2]
    budget: 100000
