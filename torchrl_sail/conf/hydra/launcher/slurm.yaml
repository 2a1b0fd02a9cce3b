# Slurm sweeps through submitit: `sail -m hydra/launcher=slurm hydra.launcher.partition=NAME seed=0,1,2 ...`
# (needs the `cluster` extra: hydra-submitit-launcher). A racetrack run needs ~2 GB and < 15 min.
defaults:
  - submitit_slurm
timeout_min: 60
cpus_per_task: 2
mem_gb: 8
nodes: 1
tasks_per_node: 1
partition: null
