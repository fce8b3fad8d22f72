# SusACER on paper_halfcheetah: the paper's hyperparameters (docs/algorithm.md) and its best
# schedule for this env (the ablation table). Merged into `algo` by experiment=paper_halfcheetah (susacer_jax/configs/config.yaml).
e0: 4
te: 300000
n: 4
batch_size: 256
buffer_size: 1000000
learning_starts: 10000
updates_per_step: 1.0
actor_lr: 3.0e-5
critic_lr: 1.0e-4
sigma0: 0.4
b: 3.0
gamma: 0.99
bound_penalty: 0.1
hidden_sizes: [256, 256]
activation: tanh
