name: inverted_pendulum
backend: null          # null = the backend measured fastest here for this env (envs.DEFAULT_BACKEND)
episode_length: 1000
time_scale: 1          # k: control k times finer than the env's own step, the same task in simulated time (docs/algorithm.md)
