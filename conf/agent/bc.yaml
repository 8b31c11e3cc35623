# @package _global_
# Behaviour cloning on the discrete cell actions of offline data (Cellworld_Offline, docs/PAPER.md §Offline RL).
# A "step" is one update; evaluated in the arena with discrete actions and the 11-field observation.
defaults:
  - override /data: mice   # the shipped mouse episodes; data.paths=[<files or folders>] for others
  - _self_
agent:
  _target_: training.agents.bc.BCAgent
  hidden: [512, 256, 128, 64]
  lr: 3.0e-4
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
experiment_name: bc
