# Checkpoints in RUN_DIR/checkpoints/ (susacer_jax/checkpoint.py): the whole train state with orbax and the host
# loop's state, validated by a checksummed manifest. A run that ends also writes one; resume=RUN_DIR continues.
every: 1                # evaluations between checkpoints; 0: no checkpoints at all
keep: 3                 # keep the newest K
replay: true            # include the replay buffer (needed to resume; false: the checkpoint can only be evaluated)
stop_after: null         # a duration (3600, 90m, 2h): stop cleanly at the first checkpoint after it; resume continues
dir: null               # where the checkpoints live; null: RUN_DIR/checkpoints. A folder outside a work tree that is
                        # laid anew keeps a run resumable (its manifest rebuilds the run folder); `~` is expanded
