# @package _global_
# Seconds-long smoke run: toy model, short episodes, a few hundred env steps. Works with every experiment.
defaults:
  - override /model: tiny
total_steps: 240
seed_steps: 60
pretrain_updates: 5
utd_ratio: 0.25
batch_size: 8
num_envs: 2
segment_len: 20
log_every: 40
env:
  max_steps: 30
eval:
  every: 120
  validation_episodes: 2
  episodes: 2
  num_envs: 2
checkpoint:
  every: 120
progress: false
