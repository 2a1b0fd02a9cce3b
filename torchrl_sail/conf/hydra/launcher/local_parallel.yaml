# Local parallel sweeps: `sail -m hydra/launcher=local_parallel seed=0,1,2 ...`
# (needs the `cluster` extra: hydra-joblib-launcher). One job per core.
defaults:
  - joblib
n_jobs: 2
