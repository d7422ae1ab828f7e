# @package _global_
# A SLURM cluster through submitit: one SLURM job per configuration of a sweep (job array).
#   python -m icp_pipeline -m experiment=table1 launcher=slurm hydra.launcher.partition=cpu
# Overrides a cluster usually needs (both null here: SLURM's default partition, no account):
#   hydra.launcher.partition=<partition>, hydra.launcher.account=<account>.
# Optional:
#   hydra.launcher.qos=..., hydra.launcher.setup=["module load python/3.11"] (shell lines run
#   before the job), hydra.launcher.array_parallelism=N (jobs of the array at once).
defaults:
  - override /hydra/launcher: submitit_slurm
hydra:
  launcher:
    name: icp_${name}        # SLURM job name, e.g. icp_table1 (Hydra's default is the module name)
    partition: null          # set hydra.launcher.partition=<partition> (null: the default one)
    account: null            # set hydra.launcher.account=<account> where jobs bill an account
    timeout_min: 120         # wall-clock limit of one job (requeued when reached, see below)
    # Requeue: on a timeout or a preemption submitit checkpoints the job and requeues it, up to
    # max_num_timeout times for timeouts (preemptions do not count). Safe: a requeued job skips
    # the cases whose results are on disk (cases/NNNNN.parquet) and computes the rest.
    max_num_timeout: 3
    signal_delay_s: 120      # SLURM warns the job this long before the time limit
    cpus_per_task: 1         # jobs are single-threaded (serial numba kernels, BLAS pinned to 1 thread)
    mem_gb: 2                # peak ~0.5 GB measured (20 humans, learned predictor); 4x headroom
    tasks_per_node: 1
    nodes: 1
