# @package _global_
# Schedules that choose themselves (docs/algorithm.md): ACER, the flagship's linear schedule (E_0 4, T_E 3e4), the
# linear schedule on a small E_0 x T_E grid with longer T_E (1.2e5 is the paper's schedule carried to 64 envs by
# learning progress, docs/tuning.md "The schedule's clock"; 3e5 the paper's on Hopper and HalfCheetah), a fixed
# population of time scales and the bandit over them, at the flagship's settings (64 envs, the tuned defaults of
# the env, 2e6 env steps), 5 seeds per program, on the default clock (total env steps). The numbers (seed, e0, te)
# of one command are one vectorised program; the schedule fixes the program, so each is its own command:
#   python -m susacer_jax.train -m +sweep=schedules env=hopper algo=acer hydra.sweep.dir=results/schedules/hopper-acer
#   python -m susacer_jax.train -m +sweep=schedules env=hopper hydra.sweep.dir=results/schedules/hopper-default
#   python -m susacer_jax.train -m +sweep=schedules env=hopper algo.e0=2,4 algo.te=120000,300000 \
#       hydra.sweep.dir=results/schedules/hopper-linear
#   python -m susacer_jax.train -m +sweep=schedules env=hopper algo.schedule=population \
#       hydra.sweep.dir=results/schedules/hopper-population
#   python -m susacer_jax.train -m +sweep=schedules env=hopper algo.schedule=bandit \
#       hydra.sweep.dir=results/schedules/hopper-bandit
# A program outlasts a sitting (the linear grid is 20 points): add checkpoint.stop_after=2h, and later give the same
# command with sweep.resume=true to continue it from its checkpoints as one program (finished pieces are skipped).
# (env=ant and env=halfcheetah the same). population and bandit keep the embedded arms [1, 2, 4, 8], undecayed, and
# the embedded target schedule (E_0 4 to 1 over T_E 3e4). The report's schedule table sets each schedule against
# ACER and the self-choosing ones against the best fixed; docs/tuning.md says how they compare at equal wall time
# (benchmarks/schedules.py measures what each schedule costs per env step):
#   python -m susacer_jax.report results/schedules --budget 2000000 --out /tmp/schedules
defaults:
  - default
  - override /hydra/launcher: vectorized

hydra:
  sweeper:
    params:
      seed: 0,1,2,3,4
