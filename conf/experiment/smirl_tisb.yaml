# @package _global_
# SMiRL and TISB together.
defaults:
  - override /intrinsic: smirl
  - override /buffer: tisb
experiment_name: smirl_tisb
