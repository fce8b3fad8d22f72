# PPO (susacer_jax/algos/ppo.py). Defaults for fast vectorised Brax training on a CPU (with the top-level
# num_envs=64: rollouts of 64 x 32 = 2048 environment steps, 10 epochs of 8 minibatches of 256, observation
# normalisation on, the step size annealed and a KL stop: docs/tuning.md, "PPO"); the paper's settings are in
# protocol/paper_*_ppo.yaml, applied by experiment=paper_*.
name: ppo
horizon: 32             # vector steps per rollout (a cycle = one rollout and its update)
minibatch_size: 256     # environment steps per minibatch; must divide num_envs * horizon
epochs: 10              # passes over each rollout
lr: 3.0e-4
lr_schedule: linear     # anneal lr to lr / R over the R rollouts of total_timesteps (CleanRL); constant: lr throughout
clip: 0.2               # surrogate clip epsilon
gae_lambda: 0.95
gamma: 0.99
target_kl: 0.02         # stop a rollout's updates once approx KL > 1.5 * target_kl; null = no early stop
value_clip: null        # null = none; see value_clip_mode
value_clip_mode: loss   # loss: min((V - R)^2, value_clip) (RLlib vf_clip_param); delta: SB3 clip_range_vf
value_coef: 0.5
entropy_coef: 0.0       # ant takes 0.01 (susacer_jax/configs/tuned/ant_ppo.yaml)
max_grad_norm: 0.5
normalize_obs: true     # running mean/std of observations (kept in actor_params, used by the evaluator too)
init_log_std: 0.0
adam_eps: 1.0e-5
hidden_sizes: [64, 64]  # separate policy and value MLPs of these sizes
activation: tanh
