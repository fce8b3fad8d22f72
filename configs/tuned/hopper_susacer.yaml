# SusACER's settings for hopper, chosen by the tuning sweeps on Brax hopper (docs/tuning.md, steps 1, 5 and 9), merged into
# `algo` over configs/algo/susacer.yaml when env=hopper (configs/config.yaml). Experiments (the paper's protocol,
# the time-scale campaign) and the tuning sweeps do not take them. `~tuned@algo` on the command line drops them.
normalize_obs: true     # step 1: higher final and AULC at both replay ratios
gamma: 0.997            # step 5: AULC 673 +- 105 against 399 +- 57 at 0.99 (9 of 9 seed pairs); full-length episodes
lr_schedule: linear     # step 9: final and AULC level, last ten evaluations higher (mean and lowest, 7 of 9 seed pairs)
