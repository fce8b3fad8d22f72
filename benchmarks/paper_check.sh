#!/usr/bin/env bash
# Reduced paper check (issue 3): SusACER (the paper's Hopper settings) and ACER on HopperBulletEnv-v0,
# 2e5 environment steps, seeds 0-2, the two algorithms side by side (one process each, seeds in turn), then the
# report. Output: benchmarks/results/paper_check/{runs,report}. About an hour on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/.."
out=benchmarks/results/paper_check
steps=${STEPS:-200000}
for algo in susacer acer; do
  (for seed in 0 1 2; do
     python -m susacer_jax.train experiment=paper_hopper algo=$algo seed=$seed total_timesteps=$steps \
       hydra.run.dir=$out/runs/$algo/seed$seed
   done) > $out/$algo.log 2>&1 &
done
wait
python -m susacer_jax.report $out/runs --out $out/report
