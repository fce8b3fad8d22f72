# SusACER on fine_hopper: the paper's best sustain schedule's E_0 for hopper (its ablation table), lasting half of the
# campaign's 2e5 steps (at env.time_scale = k both are scaled by k: keep_in_seconds.schedule).
e0: 2
te: 100000
