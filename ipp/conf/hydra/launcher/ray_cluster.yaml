# Ray via hydra-ray-launcher, onto an existing Ray cluster (`ray start --head` / `ray up` beforehand):
#   pip install hydra-ray-launcher
#   python -m ipp.sweep hydra/launcher=ray_cluster results_dir=/shared/abs/path cache_dir=/shared/cache ...
# Not named ray.yaml: that would shadow the plugin's `ray` config, which this one extends.
# Ray workers run in their own working directory and environment, so give results_dir and cache_dir as
# absolute paths on storage every node sees; the progress file's path is passed through runtime_env.
# hydra-ray-launcher 1.2.2 requires cloudpickle<3, which conflicts with joblib>=1.6 (cloudpickle>=3):
# install it in its own environment. Checked with ray 2.61 on one machine only: a `ray start --head`
# cluster (address: auto) and a throwaway one (hydra.launcher.ray.init.address=null); never multi-node.
defaults:
  - ray
  - _self_

ray:
  init:
    address: auto          # connect to the running cluster; null starts a throwaway one on this machine
    object_store_memory: null  # else the plugin sets 75 MB, which ray.init refuses for an existing cluster
    runtime_env:
      env_vars:
        IPP_SWEEP_PROGRESS: ${oc.env:IPP_SWEEP_PROGRESS,""}  # set by ipp.sweep.SweepProgress
        OMP_NUM_THREADS: "1"
        OPENBLAS_NUM_THREADS: "1"
        MKL_NUM_THREADS: "1"
  remote:
    num_cpus: 1            # one trial per CPU, one BLAS thread each
    max_retries: 0         # a failing trial is recorded in _failed/; rerun the sweep to retry it
