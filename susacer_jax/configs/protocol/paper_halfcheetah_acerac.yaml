# ACERAC on paper_halfcheetah: the authors' published settings for every PyBullet env (Łyskawa & Wawrzyński, IEEE TNNLS
# 2022; docs/algorithm.md, "ACERAC"): n 2, alpha 0.5, b 2, beta 0.1, sigma 0.4, lrs 1e-5 / 1e-4, memory 1e6,
# learning starts 1e4, minibatch 256, one gradient step per environment step. Merged into `algo` by
# experiment=paper_halfcheetah (susacer_jax/configs/config.yaml).
n: 2
alpha: 0.5
sigma: 0.4
b: 2.0
bound_penalty: 0.1
gamma: 0.99
actor_lr: 1.0e-5
critic_lr: 1.0e-4
batch_size: 256
buffer_size: 1000000
learning_starts: 10000
updates_per_step: 1.0
hidden_sizes: [256, 256]
activation: tanh
