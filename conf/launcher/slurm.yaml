# @package _global_
# A SLURM cluster; set partition etc. on the command line (hydra.launcher.partition=...).
defaults:
  - override /hydra/launcher: submitit_slurm
hydra:
  launcher:
    timeout_min: 120
    cpus_per_task: 2
    tasks_per_node: 1
    nodes: 1
