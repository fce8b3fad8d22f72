# SusACER's settings for ant, chosen by the tuning sweeps on Brax ant (docs/tuning.md, steps 6 and 9), merged into `algo`
# over configs/algo/susacer.yaml when env=ant (configs/config.yaml). Experiments (the paper's protocol) and the
# tuning sweeps do not take them. `~tuned@algo` on the command line drops them.
normalize_obs: true     # step 6: final 1734 +- 303 against 772 +- 123 (3 of 3 seed pairs); the ant walks (x velocity 1.4-2.0)
lr_schedule: linear     # step 9: final 2169 +- 204 against 1734 +- 303, AULC 9 of 9 seed pairs, steadier late evaluations
# gamma stays 0.99: hopper's 0.997 is behind on ant in 3 of 3 seed pairs (step 6)
