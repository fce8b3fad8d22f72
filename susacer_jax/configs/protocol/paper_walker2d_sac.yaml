# SAC on paper_walker2d: the paper's SAC settings (docs/algorithm.md: tau 0.005, minibatch 256,
# memory 1e6, learning start 1e4, one gradient step per environment step, reward scale 30 for Walker2D). The paper
# is silent on step sizes, networks and the temperature: 3e-4 for actor, critics and temperature, MLPs 256-256 ReLU,
# gamma 0.99 and automatic temperature tuning (target entropy -action_dim) are the common SAC defaults (Haarnoja et
# al. 2018), not the paper's word. Merged into `algo` by experiment=paper_walker2d (susacer_jax/configs/config.yaml).
tau: 0.005
reward_scale: 30
batch_size: 256
buffer_size: 1000000
learning_starts: 10000
updates_per_step: 1.0
actor_lr: 3.0e-4
critic_lr: 3.0e-4
alpha_lr: 3.0e-4
init_alpha: 1.0
gamma: 0.99
hidden_sizes: [256, 256]
activation: relu
