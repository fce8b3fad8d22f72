# @package _global_
# Schedules that choose themselves (docs/algorithm.md): ACER, the linear schedule on an E_0 x T_E grid in each clock,
# a fixed population of time scales and the bandit over them, at the flagship's settings (64 envs, the tuned
# defaults of the env, 2e6 env steps), 5 seeds per program. The numbers (seed, e0, te) of one command are one
# vectorised program; schedule and clock fix the program, so each is its own command:
#   python -m susacer_jax.train -m +sweep=schedules env=hopper algo=acer hydra.sweep.dir=results/schedules/hopper-acer
#   python -m susacer_jax.train -m +sweep=schedules env=hopper algo.e0=2,4 algo.te=30000,300000 \
#       algo.schedule_clock=total hydra.sweep.dir=results/schedules/hopper-linear-total
#   python -m susacer_jax.train -m +sweep=schedules env=hopper algo.e0=2,4 algo.te=30000 \
#       algo.schedule_clock=per_env hydra.sweep.dir=results/schedules/hopper-linear-per_env
#   python -m susacer_jax.train -m +sweep=schedules env=hopper algo.e0=2,4 algo.te=30000 \
#       algo.schedule_clock=updates hydra.sweep.dir=results/schedules/hopper-linear-updates
#   python -m susacer_jax.train -m +sweep=schedules env=hopper algo.schedule=population \
#       hydra.sweep.dir=results/schedules/hopper-population
#   python -m susacer_jax.train -m +sweep=schedules env=hopper algo.schedule=bandit \
#       hydra.sweep.dir=results/schedules/hopper-bandit
#   python -m susacer_jax.report results/schedules --out /tmp/schedules
# (env=ant and env=halfcheetah the same). population and bandit keep the embedded arms [1, 2, 4, 8], undecayed, and
# the embedded target schedule (E_0 4 to 1 over T_E 3e4).
defaults:
  - default
  - override /hydra/launcher: vectorized

hydra:
  sweeper:
    params:
      seed: 0,1,2,3,4
