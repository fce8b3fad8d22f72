# susacer_jax training config. Groups: env/ (which simulator model), algo/ (susacer, acer, sussac, sac, ppo, acerac), logger/,
# checkpoint/, experiment/ (the paper's protocol, which overrides the rest; protocol/ holds its per-algorithm settings).
# Top-level keys are the common knobs.
defaults:
  - env: ant
  - algo: susacer
  # The algorithm's settings tuned for the chosen env (susacer_jax/configs/tuned/<env>_<algo>.yaml), if it has them; experiments
  # and the tuning sweeps leave them out (override /tuned@algo: null).
  - optional tuned@algo: ${env}_${algo}
  - logger: default
  - checkpoint: default
  - _self_
  - experiment: null
  # An experiment's settings for the chosen algorithm (susacer_jax/configs/protocol/<experiment>_<algo>.yaml), if it has them.
  - optional protocol@algo: ${experiment}_${algo}

num_envs: 64            # parallel training environments
total_timesteps: 2000000  # environment steps, summed over environments (rounded up to whole evaluation intervals);
                          # 2e6 rather than 1e6: the first command's 15 minutes (docs/tuning.md, step 10)
seed: 0
resume: null            # RUN_DIR: continue that run from its newest valid checkpoint (README.md)

eval:
  interval: 30000       # environment steps between evaluations (the paper: 3e4)
  episodes: 5           # mean-action episodes per evaluation, on their own environments

# What env.time_scale=k keeps in simulated seconds (susacer_jax/time_scale.py; k = 1 changes nothing). The discount
# always becomes gamma^(1/k). Each option true scales its settings by k, false leaves them as written.
keep_in_seconds:
  budget: true          # total_timesteps, eval.interval, algo.learning_starts, algo.buffer_size x k
  schedule: true        # the sustain schedule: algo.e0 (when > 1) and algo.te x k; ACERAC's algo.alpha -> alpha^(1/k)
  horizon: true         # algo.n (SusACER, ACERAC), algo.hold_limit (SusSAC), algo.horizon (PPO) x k
  updates: true         # algo.updates_per_step / k (PPO: algo.minibatch_size x k): updates per simulated second

hydra:
  run:
    dir: ${susacer_run_dir:${resume},runs/${env.name}-${algo.name}/${now:%Y-%m-%d_%H-%M-%S}}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
  job_logging:
    root:
      level: WARNING    # keep the console for our progress lines (libraries log at INFO)
