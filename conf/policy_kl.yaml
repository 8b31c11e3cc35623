# Policy KL table: python -m training.policy_kl reference=<iql run dir> agents=[<run dir>,...]
reference: ???            # training run of the reference policy (e.g. agent=iql on the mouse data)
agents: []                # training runs to compare with it (any agent)
states: null              # data paths (mouse JSON / *.traj.pt) giving the states; null: the reference's training data
samples: 64               # sampled actions per state for non-categorical policies
definition: heldout       # kl_nats: heldout (agent mixed with uniform, weight fitted to the mouse actions) | fixed
folds: 5                  # cross-validation folds over the mouse episodes (min(folds, #episodes))
mix:                      # mixture weights searched: 0 and n log-spaced values in [lo, hi]
  lo: 1.0e-6
  hi: 1.0
  n: 31
smoothing: 1.0e-3         # fixed-ε definition and legacy marginal KL: additive smoothing per cell, both sides
sensitivity: [1.0e-2, 1.0e-3, 1.0e-4, 1.0e-6]   # ε values of the fixed-ε sensitivity table
seed: 0                   # sampling and the assignment of episodes to folds
device: cpu
num_threads: 1
hydra:
  run:
    dir: outputs/policy_kl/${now:%Y-%m-%d_%H-%M-%S}-${launch_id:}
  job:
    chdir: false
