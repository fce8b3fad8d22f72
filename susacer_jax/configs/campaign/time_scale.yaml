# The same tasks at finer control: env.time_scale = k in {1, 3, 10} (docs/algorithm.md, "Finer control"), SusACER
# against ACER, each at the same simulated-time budget (budgets and intervals count steps of the env's own control
# step; keep_in_seconds keeps the discount, the schedule, n and the updates per simulated second). Grids in order of
# priority; the folders are <env>-<algo>-k<k>/seed<s> (PyBullet: <env>-<algo>-pybullet_k<k>).
#   python -m susacer_jax.campaign time_scale --stop-after 2h     # advance it; call again to continue
#   python -m susacer_jax.report results/time_scale results/paper_reduced/hopper-*   # return against k
# The PyBullet Hopper at k = 1 is paper_reduced's hopper grid (the same settings, 1e5 steps); here only k = 10.
root: results/time_scale
workers: null
stop_after: null
finish_runs: false        # true: after stop_after start no run, but let the running ones reach their target
keep_checkpoints: false
overrides: [eval.episodes=5]
grids:
  # 1. Brax hopper (spring), 2e5 steps of its own 8 ms control step (1600 simulated seconds); seed 0 at
  #    every k first, then seeds 1 and 2.
  - {experiments: [fine_hopper], algos: [susacer, acer], seeds: [0], budget: 200000, tag: k1}
  - {experiments: [fine_hopper], algos: [susacer, acer], seeds: [0], budget: 200000, tag: k3, overrides: [env.time_scale=3]}
  - {experiments: [fine_hopper], algos: [susacer, acer], seeds: [0], budget: 200000, tag: k10, overrides: [env.time_scale=10]}
  - {experiments: [fine_hopper], algos: [susacer, acer], seeds: [1, 2], budget: 200000, tag: k1}
  - {experiments: [fine_hopper], algos: [susacer, acer], seeds: [1, 2], budget: 200000, tag: k3, overrides: [env.time_scale=3]}
  # 2. Brax halfcheetah (spring), 2e5 steps of its own 50 ms control step (1e4 simulated seconds); its k = 1 and 3
  #    come before the long k = 10 runs (about 55 minutes each on one core), so both tasks are seen early.
  - {experiments: [fine_halfcheetah], algos: [susacer, acer], seeds: [0], budget: 200000, tag: k1}
  - {experiments: [fine_halfcheetah], algos: [susacer, acer], seeds: [0], budget: 200000, tag: k3, overrides: [env.time_scale=3]}
  - {experiments: [fine_halfcheetah], algos: [susacer, acer], seeds: [1, 2], budget: 200000, tag: k1}
  - {experiments: [fine_halfcheetah], algos: [susacer, acer], seeds: [1, 2], budget: 200000, tag: k3, overrides: [env.time_scale=3]}
  - {experiments: [fine_hopper], algos: [susacer, acer], seeds: [1, 2], budget: 200000, tag: k10, overrides: [env.time_scale=10]}
  - {experiments: [fine_halfcheetah], algos: [susacer, acer], seeds: [0], budget: 200000, tag: k10, overrides: [env.time_scale=10]}
  - {experiments: [fine_halfcheetah], algos: [susacer, acer], seeds: [1, 2], budget: 200000, tag: k10, overrides: [env.time_scale=10]}
  # 3. PyBullet Hopper at the paper's settings at k = 10, to 1e5 steps of its own 16.5 ms step (1e6 env steps),
  #    evaluated as paper_reduced evaluates (every 1e4 steps).
  - {experiments: [paper_hopper], algos: [susacer, acer], seeds: [0, 1, 2], budget: 100000, tag: pybullet_k10,
     overrides: [env.time_scale=10, eval.interval=10000]}
