# Dask distributed: the sweep's jobs on the workers of a running Dask scheduler, one trial per task
# (hydra_plugins/ipp_dask_launcher; `pip install '.[cluster]'`; set-up and SLURM comparison: docs/cluster.md).
#   dask scheduler                                          # on the head node: tcp://head:8786
#   DASK_DISTRIBUTED__WORKER__DAEMON=False dask worker tcp://head:8786 --nthreads N  # every node: N trials at once
#   python -m ipp.sweep hydra/launcher=dask hydra.launcher.scheduler=tcp://head:8786 \
#       results_dir=/shared/results cache_dir=/shared/cache planner=ipp,coverage,random
# results_dir and cache_dir: absolute paths on storage every worker sees, under the same path. A worker that dies
# mid-trial: its trial is rescheduled on another worker; a rerun of the same command runs anything left.
defaults:
  - dask_distributed
  - _self_

scheduler: null          # tcp://host:8786; null: Dask's own scheduler-address setting ($DASK_SCHEDULER_ADDRESS)
connect_timeout_s: 30.0  # s for the scheduler to answer and its first worker to be there
env: [IPP_SWEEP_PROGRESS, IPP_PLUGINS]  # copied from this process into each job (workers inherit nothing)
