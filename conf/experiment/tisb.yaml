# @package _global_
# TD-MPC2 with the Trauma-Inspired Safety Buffer (50 % negative windows, rewards < 0 x200 when sampled).
defaults:
  - override /buffer: tisb
experiment_name: tisb
