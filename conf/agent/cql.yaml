# @package _global_
# Discrete CQL on offline data: TorchRL's discrete-CQL example settings (the authors' are not documented).
# A "step" is one update; evaluated in the arena with discrete actions and the 11-field observation.
defaults:
  - override /data: mice   # the shipped mouse episodes; data.paths=[<files or folders>] for others
  - _self_
agent:
  _target_: training.agents.cql.CQLAgent
  hidden: [256, 256]
  tau: 0.005
  loss_function: l2
  lr: 1.0e-3
  grad_clip_norm: null
env:
  action: discrete
  observation: full11     # models fitted on mouse data see the 11 original fields
  episode_mode: terminate
discount: 0.99
batch_size: 256
total_steps: 20000        # updates
eval:
  every: 5000
checkpoint:
  every: 5000
experiment_name: cql
