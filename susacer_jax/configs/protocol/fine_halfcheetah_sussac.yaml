# SusSAC on fine_halfcheetah: SusACER's schedule on the same experiment (protocol/fine_halfcheetah_susacer.yaml), so that the
# sustained members of the exploration campaign (susacer_jax/configs/campaign/exploration.yaml) explore alike.
e0: 4
te: 100000
