# @package _global_
# Tuning the embedded SusACER defaults, second step (docs/tuning.md): the replay buffer and the step sizes, at 1/16
# updates per env step with observation normalisation on, 3 seeds per point, each point 5e4 gradient steps
# (8e5 env steps). Step 1's normalised 1/16 points (results/tuning/hopper-ups0.0625) are the control: buffer 1e6,
# actor / critic step sizes 1e-4 / 3e-4. The step sizes are numbers, so a grid of them is one vectorised program;
# the buffer size is a shape, so each size is its own program:
#   python -m susacer_jax.train -m +sweep=tune_steps env=hopper algo.buffer_size=100000 \
#       hydra.sweep.dir=results/tuning/hopper-buffer1e5
#   python -m susacer_jax.train -m +sweep=tune_steps env=hopper algo.actor_lr=3e-4 algo.critic_lr=3e-4,1e-3 \
#       hydra.sweep.dir=results/tuning/hopper-actor3e-4
#   python -m susacer_jax.train -m +sweep=tune_steps env=hopper algo.critic_lr=1e-3 \
#       hydra.sweep.dir=results/tuning/hopper-critic1e-3
#   python -m susacer_jax.report results/tuning --out /tmp/tuning
defaults:
  - default
  - override /tuned@algo: null   # tuning starts from susacer_jax/configs/algo/, so its stored runs reproduce
  - override /hydra/launcher: vectorized

algo:
  normalize_obs: true
  updates_per_step: 0.0625
total_timesteps: 800000

checkpoint:
  keep: 1                 # a sweep point's folder holds one checkpoint (for resuming an interrupted sweep)

hydra:
  sweeper:
    params:
      seed: 0,1,2
