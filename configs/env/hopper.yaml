name: hopper
backend: null          # null = the backend measured fastest here for this env (envs.DEFAULT_BACKEND)
episode_length: 1000
