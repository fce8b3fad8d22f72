# A verdict on the paper's largest claimed margin: PyBullet HalfCheetah at the paper's protocol, SusACER at its best
# schedule (E_0 4, T_E 3e5) against ACER, five seeds each (docs/results.md, "HalfCheetah verdict": the measures,
# the test and the decision rule, written before the runs finished). Evaluation every 1e4 env steps with 5
# mean-action episodes, paper_reduced's grid, so the first 3e5 steps of seeds 0-2 repeat its stored runs.
#   python -m susacer_jax.campaign halfcheetah_verdict --stop-after 2h     # advance it; call again to continue
#   python -m susacer_jax.campaign halfcheetah_verdict --status
#   python -m susacer_jax.report results/halfcheetah_verdict --budget 300000 --budget 1000000 --threshold 2000 \
#       --threshold 2500 --page docs/halfcheetah_verdict.md
# The runs will be extended toward the paper's 3e6 steps, so each keeps its last checkpoint (never committed), in a
# folder outside the work tree: a run in progress continues from it in the next sitting even on a fresh checkout.
root: results/halfcheetah_verdict
workers: null
stop_after: null
finish_runs: false
keep_checkpoints: true    # extended later: a finished run keeps its last checkpoint
checkpoint_root: ~/.cache/susacer_jax/checkpoints/halfcheetah_verdict
overrides: [eval.interval=10000, eval.episodes=5]
grids:
  # 1. Both arms, seeds 0-4, to 1e6 env steps; seed by seed, the two algorithms side by side.
  - experiments: [paper_halfcheetah]
    algos: [susacer, acer]
    seeds: [0, 1, 2, 3, 4]
    budget: 1000000
  # 2. The rule left the final result open at 1e6 with 5 seeds (docs/results.md, "HalfCheetah verdict"): seeds 5
  #    and 6 of both arms, so that the 1e6 decision is made again over 7 seeds per arm. No seeds after these.
  - experiments: [paper_halfcheetah]
    algos: [susacer, acer]
    seeds: [5, 6]
    budget: 1000000
  # 3. Toward the paper's 3e6: seeds 0-4 of both arms (the ten runs) extended from their kept final checkpoints,
  #    in slices; reported at each budget all ten have reached.
  - experiments: [paper_halfcheetah]
    algos: [susacer, acer]
    seeds: [0, 1, 2, 3, 4]
    budget: 3000000
