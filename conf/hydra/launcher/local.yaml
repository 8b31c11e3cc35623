# Local parallel sweeps: python -m training.train -m hydra/launcher=local experiment=tdmpc2,tisb seed=0,1
# (joblib processes; keep num_threads=1 per job on a laptop).
defaults:
  - joblib
n_jobs: 2
