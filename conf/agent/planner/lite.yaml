# MPPI with a CPU planning budget (docs/TD_MPC2.md §CPU cost, "lite planning"): 128 samples, 3 iterations, 16
# elites, 8 policy trajectories — about 8x cheaper per plan than the official 512 x 6.
defaults:
  - mppi
  - _self_
num_samples: 128
iterations: 3
num_elites: 16
num_pi_trajs: 8
