# SusSAC on fine_hopper: SusACER's schedule on the same experiment (protocol/fine_hopper_susacer.yaml), so that the
# sustained members of the exploration campaign (susacer_jax/configs/campaign/exploration.yaml) explore alike.
e0: 2
te: 100000
