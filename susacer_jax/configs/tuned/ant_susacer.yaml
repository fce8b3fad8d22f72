# SusACER's settings for ant, chosen by the tuning sweeps on Brax ant (docs/tuning.md), merged into `algo`
# over susacer_jax/configs/algo/susacer.yaml when env=ant (susacer_jax/configs/config.yaml). Experiments (the paper's protocol) and the
# tuning sweeps do not take them. `~tuned@algo` on the command line drops them.
normalize_obs: true     # the ant walks with normalised inputs and stands without (docs/tuning.md)
lr_schedule: linear     # a higher final return and steadier late evaluations than constant step sizes
# gamma stays 0.99: hopper's 0.997 is behind on ant (docs/tuning.md)
