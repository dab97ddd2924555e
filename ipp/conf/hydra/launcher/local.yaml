# submitit's local executor: every trial in its own process on this machine, with the same job folders and
# logs as on SLURM. For trying the cluster path before submitting; it starts ALL jobs at once (no
# array_parallelism), so keep such sweeps small. `python -m ipp.sweep hydra/launcher=local ...`
defaults:
  - submitit_local
  - _self_

submitit_folder: ${hydra.sweep.dir}/submitit/%j  # logs and pickles, inside results_dir/_hydra/<time>/
timeout_min: 60
cpus_per_task: 1    # one BLAS thread per job (ipp.sweep limits it with threadpoolctl)
tasks_per_node: 1
nodes: 1
name: ipp
