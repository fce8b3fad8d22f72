# SusSAC: SAC whose behaviour policy sustains actions with SusACER's process and schedule (E_t from E_0 to 1 over
# T_E steps, held at most hold_limit steps); the learner is SAC's. Defaults are for fast vectorised Brax training
# (64 envs, 4 updates of batch 256 per vector step); the paper-style settings per env are in
# protocol/paper_*_sussac.yaml, applied by experiment=paper_*.
name: sussac
e0: 4.0                 # initial expected hold length E_0 (>= 1; 1 is SAC)
te: 30000               # environment steps over which E_t falls linearly to 1
schedule_clock: total   # what T_E counts: total (env steps over all envs), per_env (env steps of one env), updates
hold_limit: 4           # L_max: a new action after this many steps of one (SusACER uses n = 4)
batch_size: 256
buffer_size: 1000000    # environment steps stored, over all environments
learning_starts: 10000  # environment steps before the first update
updates_per_step: 0.0625  # gradient steps per environment step (1/16 = 4 per vector step of 64 envs)
actor_lr: 3.0e-4
critic_lr: 3.0e-4
alpha_lr: 3.0e-4        # step size of the entropy temperature (target entropy -action_dim)
init_alpha: 1.0         # initial temperature
target_entropy: null    # null = -action_dim
tau: 0.005              # Polyak step of the target critics
gamma: 0.99
reward_scale: 1.0       # rewards are multiplied by this in the critic target
hidden_sizes: [256, 256]
activation: relu
adam_eps: 1.0e-8
noise_beta: 0           # exploration noise colour, 1/f^beta (Eberhard et al. 2023): 0 white (SAC's), 1 pink, 2 red
noise_length: null      # T, steps per coloured sequence (fresh at each episode start); null = the episode length
noise_fmin: 0.0         # low-frequency cutoff in cycles per step (flat spectrum below it); 0 = 1/T
