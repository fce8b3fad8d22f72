"""The pieces an algorithm is built from, each a small pure module: the sustain process, the replay buffer,
the loss functions, the policy distributions, the networks and the observation normaliser."""
