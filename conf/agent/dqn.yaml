# @package _global_
# Double DQN on the discrete free-cell action (295 cells): the authors' stable-baselines3 script and its library
# defaults (docs/PAPER.md §Model-free baselines). The authors fed the raw 11-field observation: env.observation=full11.
agent:
  _target_: training.agents.dqn.DQNAgent
  hidden: [64, 64]
  lr: 1.0e-4
  double_dqn: true
  loss_function: smooth_l1
  grad_clip_norm: 10.0
  target_update: 10000    # updates between target copies
  eps_start: 1.0
  eps_end: 0.05
  eps_fraction: 0.1       # of total_steps
env:
  action: discrete
  episode_mode: terminate
discount: 0.99
batch_size: 32
buffer_capacity: ${total_steps}   # SB3's 1e6 exceeds the 100k-step run
seed_steps: 100
pretrain_updates: 0
utd_ratio: 1.0
experiment_name: dqn
