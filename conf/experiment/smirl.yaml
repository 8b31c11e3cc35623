# @package _global_
# TD-MPC2 with SMiRL (per-episode Gaussian density bonus, observation augmented with its statistics).
defaults:
  - override /intrinsic: smirl
experiment_name: smirl
