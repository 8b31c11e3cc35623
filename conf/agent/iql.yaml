# @package _global_
# Discrete IQL on offline data, the paper's "mouse policy": the authors' Cellworld_Offline settings
# (docs/PAPER.md §Offline RL). A "step" is one update; evaluated in the arena with discrete actions, 11 fields.
defaults:
  - override /data: mice   # the shipped mouse episodes; data.paths=[<files or folders>] for others
  - _self_
agent:
  _target_: training.agents.iql.IQLAgent
  hidden: [256, 256]
  lr: 3.0e-4
  expectile: 0.8
  temperature: 100.0      # advantage temperature; weights exp(A * T) clipped at 100 inside the loss
  num_qvalue_nets: 2
  loss_function: l2
  target_update: 10       # updates between hard target copies
  grad_clip_norm: 100.0
env:
  action: discrete
  observation: full11
  episode_mode: terminate
discount: 0.99
batch_size: 256
total_steps: 20000        # updates
eval:
  every: 5000
checkpoint:
  every: 5000
experiment_name: iql
