# PPO's settings for ant, chosen by the tuning sweeps on Brax ant (docs/tuning.md, "PPO"), merged into `algo` over
# susacer_jax/configs/algo/ppo.yaml when env=ant (susacer_jax/configs/config.yaml). Experiments (the paper's protocol) and the tuning sweeps
# do not take them. `~tuned@algo` on the command line drops them.
entropy_coef: 0.01      # keeps what PPO learns on ant to the end of the run (docs/tuning.md, "PPO")
