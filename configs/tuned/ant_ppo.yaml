# PPO's settings for ant, chosen by the tuning sweeps on Brax ant (docs/tuning.md, "PPO"), merged into `algo` over
# configs/algo/ppo.yaml when env=ant (configs/config.yaml). Experiments (the paper's protocol) and the tuning sweeps
# do not take them. `~tuned@algo` on the command line drops them.
entropy_coef: 0.01      # final 10008 +- 1256 against 6322 +- 527 (3 of 3 seed pairs), final / best 1.00 against 0.82
