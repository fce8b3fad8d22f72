# PPO on paper_halfcheetah: the paper's PPO settings (docs/algorithm.md: GAE lambda 0.95,
# minibatch 64, horizon 2048, 10 epochs, value clipping 10, target KL 0.01, lr 3e-4, clip 0.2). Where the paper is
# silent: gamma 0.99, networks 64-64 tanh (Stable-Baselines3's MlpPolicy default), no observation normalisation,
# no entropy bonus, gradient norm 0.5 (SB3 defaults). "Value clipping 10" is read as RLlib's vf_clip_param (the
# squared value error clipped at 10); value_clip_mode=delta gives SB3's clip_range_vf reading instead.
horizon: 2048
minibatch_size: 64
epochs: 10
lr: 3.0e-4
lr_schedule: constant   # SB3's default; the paper names no schedule
clip: 0.2
gae_lambda: 0.95
gamma: 0.99
target_kl: 0.01
value_clip: 10.0
value_clip_mode: loss
value_coef: 0.5
entropy_coef: 0.0
max_grad_norm: 0.5
normalize_obs: false
init_log_std: 0.0
hidden_sizes: [64, 64]
activation: tanh
