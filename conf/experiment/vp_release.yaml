# @package _global_
# The authors' released VP run, setting for setting (docs/PAPER.md §Released settings): 5M model, batch 512,
# TISB at 35 %, 5 MPPI iterations, min-of-two planning value, no exploration noise, the fork's [0,1] action box
# and policy loss.
# About 1.2 s per env step on 2 CPU cores (~34 h for 100k steps): meant for a GPU or a cluster.
defaults:
  - override /agent: tdmpc2
  - override /model: paper
  - override /buffer: tisb_release
  - override /value: variance_penalized
experiment_name: vp_release
seed: 2577
batch_size: 512
num_envs: 1
utd_ratio: 1.0
pretrain_updates: null
eval:
  every: 4000
  validation_episodes: 100   # the release evaluates 100 episodes every time and keeps the best
  episodes: 100
model:
  action_space: unit
agent:
  loss:
    policy_loss: fork
  planner:
    iterations: 5
    plan_value: min
    train_noise: 0.0
