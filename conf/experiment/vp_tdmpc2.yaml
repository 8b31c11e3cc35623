# @package _global_
# VP-TD-MPC2 as the paper ran it: the variance-penalised target together with TISB sampling.
defaults:
  - override /buffer: tisb
  - override /value: variance_penalized
experiment_name: vp_tdmpc2
