# The default launcher (config.yaml): joblib on this machine with `n_jobs` worker processes, one BLAS
# thread each. It extends the joblib plugin's `joblib` config and adds `n_jobs: ${n_jobs}` here, not in
# config.yaml's `hydra.launcher`, so that other launchers (whose schemas have no n_jobs) compose too.
# Not named joblib.yaml: that would shadow the plugin's config and then include itself.
defaults:
  - joblib
  - _self_

n_jobs: ${n_jobs}
