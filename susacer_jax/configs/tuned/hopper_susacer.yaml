# SusACER's settings for hopper, chosen by the tuning sweeps on Brax hopper (docs/tuning.md), merged into
# `algo` over susacer_jax/configs/algo/susacer.yaml when env=hopper (susacer_jax/configs/config.yaml). Experiments (the paper's protocol,
# the time-scale campaign) and the tuning sweeps do not take them. `~tuned@algo` on the command line drops them.
normalize_obs: true     # a higher final return and AULC at every replay ratio tried
gamma: 0.997            # the hopper stays up for whole episodes, and learns faster than at 0.99
lr_schedule: linear     # steadier late evaluations than constant step sizes, at the same final return
