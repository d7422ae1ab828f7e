# @package _global_
# SLURM's code path run locally (tests the submitit launcher without a cluster).
defaults:
  - override /hydra/launcher: submitit_local
hydra:
  launcher:
    timeout_min: 60
    cpus_per_task: 1
    tasks_per_node: 1
    nodes: 1
