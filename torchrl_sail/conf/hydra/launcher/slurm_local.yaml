# The same resources as `slurm`, run by submitit's local executor (for testing a sweep
# setup without a cluster): `sail -m hydra/launcher=slurm_local ...`
defaults:
  - submitit_local
timeout_min: 60
cpus_per_task: 1
mem_gb: 8
nodes: 1
tasks_per_node: 1
