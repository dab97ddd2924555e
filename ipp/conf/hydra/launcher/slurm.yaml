# SLURM via submitit: one array task per trial, `pip install '.[cluster]'` first.
#   python -m ipp.sweep hydra/launcher=slurm hydra.launcher.partition=<name> planner=ipp,coverage,random
# results_dir and cache_dir must be on a filesystem the compute nodes share. Jobs inherit the submitting
# environment (sbatch --export=ALL, SLURM's default), including the same Python at the same path.
defaults:
  - submitit_slurm
  - _self_

submitit_folder: ${hydra.sweep.dir}/submitit/%j  # sbatch scripts, pickles, <job>_<task>_log.out/.err
partition: null         # your cluster's partition: hydra.launcher.partition=...
account: null
qos: null
timeout_min: 60         # a tank trial takes a few minutes; the first one per scene also computes geodesics
cpus_per_task: 1        # one BLAS thread per job
mem_gb: 4               # a 2190-facet tank trial peaks at 0.5 GB; dense covariances grow with facets²
tasks_per_node: 1
nodes: 1
array_parallelism: 64   # array tasks running at once
max_num_timeout: 0      # a timed-out trial is not requeued; rerun the command to resume
name: ipp
setup:                  # run in the sbatch script before srun
  - export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1  # one BLAS / OpenMP thread
  # the sweep's progress file, also where sbatch does not pass the environment on (SBATCH_EXPORT=NONE)
  - export IPP_SWEEP_PROGRESS='${oc.env:IPP_SWEEP_PROGRESS,""}'
additional_parameters: {}  # any other sbatch option, e.g. {mail-type: END, mail-user: me@example.org}
