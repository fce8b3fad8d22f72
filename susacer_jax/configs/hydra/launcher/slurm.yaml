# Slurm through Hydra's submitit launcher (hydra-submitit-launcher): one Slurm array task per job.
#   python -m susacer_jax.train -m hydra/launcher=slurm env=hopper seed=0,1,2,3,4 \
#       hydra.launcher.partition=gpu hydra.launcher.timeout_min=600
# Every field of submitit_slurm can be overridden (hydra.launcher.account, .qos, .constraint, .setup, ...);
# see hydra_plugins/hydra_submitit_launcher/config.py. Each job is one `train()` run, as with the basic launcher.
# To vectorise on the cluster instead (a grid as one program on one GPU node), submit one job that runs
#   python -m susacer_jax.train -m hydra/launcher=vectorized ...
# (e.g. with sbatch), or split a large grid into a few such commands, one per node.
defaults:
  - submitit_slurm

timeout_min: 720          # minutes before Slurm stops a job (2M steps on one GPU fit easily)
nodes: 1
tasks_per_node: 1
cpus_per_task: 8          # XLA host threads; the envs run on the GPU
gpus_per_node: 1
mem_gb: 32                # the replay buffer is ~0.3 GB per run at the default 1e6 steps; headroom for XLA
array_parallelism: 64     # at most this many jobs of the array at once
max_num_timeout: 0        # no automatic resubmission (resuming from checkpoints is not wired to submitit)
partition: null           # set for your cluster: hydra.launcher.partition=...
# Logs of each job: ${hydra.sweep.dir}/.submitit/<job id>/
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
setup:
  - export XLA_PYTHON_CLIENT_PREALLOCATE=false   # several processes may share a node's GPUs
