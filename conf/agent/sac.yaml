# @package _global_
# SAC on the continuous (x, y, wait) action: the authors' stable-baselines3 script
# (docs/PAPER.md §Model-free baselines).
agent:
  _target_: training.agents.sac.SACAgent
  hidden: [256, 256]
  num_qvalue_nets: 2
  lr: 3.0e-4
  tau: 0.005              # Polyak rate of the target critics
  alpha_init: 1.0         # SB3 "auto" entropy coefficient: starts at 1, target entropy -dim(A)
  target_entropy: auto
  loss_function: l2
  grad_clip_norm: null
env:
  episode_mode: terminate # episodes end at the goal (no forced fixed length)
discount: 0.99
batch_size: 256           # transitions
buffer_capacity: 100000
seed_steps: 100           # SB3 learning_starts
pretrain_updates: 0
utd_ratio: 1.0            # one gradient step per env step (train_freq 1)
experiment_name: sac
