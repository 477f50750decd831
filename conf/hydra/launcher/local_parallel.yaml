# Local parallel sweep (hydra-joblib-launcher, the `cluster` extra: pip install -e ".[cluster]"):
# n_jobs sweep points at once on this machine, each
# in its own worker process (joblib's loky backend). Every job still trains on one device, so
# give each job a share of the machine: on a CPU, torch threads per job ~ cores / n_jobs
# (OMP_NUM_THREADS); on one GPU, n_jobs > 1 only when the jobs fit its memory together.
#   python train.py --multirun sweep=bfm_depth hydra/launcher=local_parallel hydra.launcher.n_jobs=3
# The plugin's own config is `hydra/launcher=joblib` (n_jobs=-1: one job per CPU core).
defaults:
  - joblib

n_jobs: 2             # sweep points running at the same time
prefer: processes     # separate processes: each job has its own CUDA context and RNG state
verbose: 0            # > 0: joblib prints progress messages
timeout: null         # seconds per job (loky backend); null = no limit
