# @package _global_
# The variance-penalised TD target alone (uniform replay, no TISB): VP-TD-MPC2 less its sampler, to tell the
# penalty's effect from TISB's (the paper_regime study's `vp` arm).
defaults:
  - override /value: variance_penalized
experiment_name: vp
