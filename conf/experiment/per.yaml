# @package _global_
# TD-MPC2 with prioritized experience replay (priority = |TD error| of the window start).
defaults:
  - override /buffer: per
experiment_name: per
