# ACERAC (Łyskawa & Wawrzyński, "ACERAC: Efficient reinforcement learning in fine time discretization", IEEE TNNLS
# 2022; docs/algorithm.md, "ACERAC"): AR(1) exploration noise, one importance weight per window of n steps, a Q(s, u)
# critic. The algorithm's numbers are the authors' published ones (protocol/paper_*_acerac.yaml repeats them with the
# paper's cadence); the update cadence is SusACER's vectorised default (updates_per_step 1/16 at 64 envs), not tuned.
name: acerac
n: 2                    # window length (the paper's n; keep_in_seconds.horizon multiplies it by env.time_scale)
alpha: 0.5              # the noise's lag-1 autocorrelation, in [0, 1) (0: white noise; keep_in_seconds.schedule: alpha^(1/k))
sigma: 0.4              # the noise's marginal std, in action units (a constant of the algorithm)
b: 2.0                  # soft truncation of the window's importance weight, b * tanh(rho / b)
bound_penalty: 0.1      # beta: coefficient of the window mean of sum_a max(0, |mu_a| - 1)^2
gamma: 0.99
actor_lr: 1.0e-5
critic_lr: 1.0e-4
batch_size: 256
buffer_size: 1000000    # environment steps stored, over all environments
learning_starts: 10000  # environment steps before the first update
updates_per_step: 0.0625  # gradient steps per environment step (1.0 = the paper; 1/16 = 4 per vector step of 64)
hidden_sizes: [256, 256]
activation: tanh
adam_eps: 1.0e-7
