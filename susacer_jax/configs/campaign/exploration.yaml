# The temporally-correlated exploration family side by side (docs/algorithm.md): autocorrelated (ACERAC) and
# coloured (pink noise, algo.noise_beta=1) beside the white and sustained runs stored by paper_reduced and
# time_scale, with the same settings and seeds, so that each new row sits beside rows that already exist.
# Grids in order of cost, the cheapest first (a Brax run at 4 envs takes about 7 minutes of a core, a PyBullet one
# at 1e5 env steps about 15, a k = 10 one about 45 (Brax) or 2 hours (PyBullet)), so whole tables arrive first;
# a tag names the folder <env>-<algo>-<tag>/seed<s>.
#   python -m susacer_jax.campaign exploration --stop-after 2h     # advance it; call again to continue
#   python -m susacer_jax.campaign exploration --status
#   python -m susacer_jax.report results/exploration results/paper_reduced    # beside the stored rows
root: results/exploration
workers: null             # runs at once; null: one per core, each pinned to its core (docs/benchmarks.md)
stop_after: null
finish_runs: false
keep_checkpoints: false
# A run part-way when a sitting ends keeps its newest checkpoint here, outside the work tree: its uncommitted
# folder can be removed and is rebuilt from it when the campaign is called again.
checkpoint_root: ~/.cache/susacer_jax/checkpoints/exploration
overrides: [eval.episodes=5]
grids:
  # 1. Brax hopper, then halfcheetah, at the time-scale campaign's settings, k = 1: ACERAC, SAC, SusSAC, SAC-pink
  #    beside its SusACER and ACER (one env's table whole before the next).
  - {experiments: [fine_hopper], algos: [acerac, sac, sussac], seeds: [0, 1, 2], budget: 200000, tag: k1}
  - {experiments: [fine_hopper], algos: [sac], seeds: [0, 1, 2], budget: 200000, tag: pink_k1,
     overrides: [algo.noise_beta=1]}
  - {experiments: [fine_halfcheetah], algos: [acerac, sac, sussac], seeds: [0, 1, 2], budget: 200000, tag: k1}
  - {experiments: [fine_halfcheetah], algos: [sac], seeds: [0, 1, 2], budget: 200000, tag: pink_k1,
     overrides: [algo.noise_beta=1]}
  # 2. PyBullet at the paper's protocol, 1e5 env steps, evaluated as paper_reduced is: ACERAC on the four tasks.
  - experiments: [paper_hopper, paper_halfcheetah, paper_walker2d, paper_ant]
    algos: [acerac]
    seeds: [0, 1, 2]
    budget: 100000
    overrides: [eval.interval=10000]
  # 3. PyBullet Hopper: pink noise for SAC and SusSAC, and SusSAC with white noise (paper_reduced holds SAC's).
  - {experiments: [paper_hopper], algos: [sac, sussac], seeds: [0, 1, 2], budget: 100000, tag: pink,
     overrides: [eval.interval=10000, algo.noise_beta=1]}
  - {experiments: [paper_hopper], algos: [sussac], seeds: [0, 1, 2], budget: 100000,
     overrides: [eval.interval=10000]}
  # 4. ACERAC at 10x finer control (n 2k, alpha^(1/k): keep_in_seconds), the same simulated-time budgets.
  - {experiments: [fine_hopper, fine_halfcheetah], algos: [acerac], seeds: [0, 1, 2], budget: 200000, tag: k10,
     overrides: [env.time_scale=10]}
  - {experiments: [paper_hopper], algos: [acerac], seeds: [0, 1, 2], budget: 100000, tag: pybullet_k10,
     overrides: [env.time_scale=10, eval.interval=10000]}
