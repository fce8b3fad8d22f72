# SusACER (docs/algorithm.md). Defaults are tuned for fast vectorised Brax training on a CPU; the paper's settings
# are in protocol/paper_*_susacer.yaml, applied by experiment=paper_* (updates_per_step 1, num_envs 1, lrs 3e-5 / 1e-4).
name: susacer
e0: 4.0                 # initial expected hold length E_0 (>= 1; 1 is ACER)
te: 30000               # environment steps over which E_t falls linearly to 1
n: 4                    # trajectory length, also the hold limit L_max
batch_size: 256
buffer_size: 1000000    # environment steps stored, over all environments
learning_starts: 10000  # environment steps before the first update
updates_per_step: 0.0625  # gradient steps per environment step (1.0 = the paper; 1/16 = 4 per vector step of 64)
actor_lr: 1.0e-4
critic_lr: 3.0e-4
lr_schedule: constant   # linear: both step sizes fall as 1 - t / T over total_timesteps T, to 1 / cycles (docs/algorithm.md)
sigma0: 0.4             # action std at E = 1; sigma_t = sigma0 / sqrt(min(E_t, n))
scale_std: true         # false keeps sigma0 fixed, as the released code does
b: 3.0                  # soft truncation of importance weights, b * tanh(x / b)
gamma: 0.99
bound_penalty: 0.1      # coefficient of sum_k max(0, |mu_k| - 1)^2 (released code; not in the paper)
normalize_obs: false    # standardise the networks' inputs by running observation statistics (not in the paper)
actor_output_scale: 1.0  # the actor's output kernel is normc times this (1: the released code; 0.01: near-zero first actions)
hidden_sizes: [256, 256]
activation: tanh
adam_eps: 1.0e-7
# Which expected hold each environment acts with (docs/algorithm.md, "Schedules that choose themselves"). linear: E_t
# above for every environment; population: environment i holds arm i mod K of `arms`; bandit: a sliding-window
# Thompson sampler moves environment slots between the arms at episode starts. The target policy (the critic's
# values, the importance weights) keeps the linear schedule's E_t in every case.
schedule: linear
schedule_clock: total   # what t and T_E count: total (env steps over all envs), per_env (env steps of one env), updates
arms: [1, 2, 4, 8]      # the arms' initial expected hold lengths (population, bandit)
arms_te: 0              # clock time over which every arm falls to 1, as E_t does; 0: the arms keep their E
bandit_window: 16       # finished episodes per arm that the bandit's posterior remembers
bandit_floor: 0.1       # probability that a starting episode's arm is drawn uniformly (no arm's evidence goes stale)
