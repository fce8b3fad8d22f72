# SusACER on fine_halfcheetah: the paper's best sustain schedule's E_0 for halfcheetah (its ablation table), lasting half of the
# campaign's 2e5 steps (at env.time_scale = k both are scaled by k: keep_in_seconds.schedule).
e0: 4
te: 100000
