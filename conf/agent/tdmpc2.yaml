# TD-MPC2 (official defaults, docs/TD_MPC2.md §Defaults; the authors' fork differs where noted, §Fork).
defaults:
  - base_tdmpc2
  - _self_
_target_: training.agents.tdmpc2.TDMPC2Agent
name: tdmpc2
horizon: 3
lr: 3.0e-4
enc_lr_scale: 0.3
grad_clip_norm: 20.0
tau: 0.01                 # Polyak rate of the target Q heads
precision: fp32           # fp32 | bf16 | auto: autocast of the update's forward and the planner (modules/precision.py;
                          # pays only with bf16 matrix units; auto: bf16 on CUDA or such a CPU, recorded in summary.json)
train_mpc: true           # plan while collecting (false: act with the policy prior; eval follows eval.mpc)
loss:                     # losses.TDMPC2Loss's options
  _target_: losses.TDMPC2Loss
  _partial_: true         # called with the world model
  rho: 0.5
  consistency_coef: 20.0
  reward_coef: 0.1
  value_coef: 0.1
  entropy_coef: 1.0e-4
  policy_q: avg           # avg (official) | min
  policy_loss: official   # official | fork
  scale_tau: 0.01
planner:                  # modules.MPPIPlanner's options
  _target_: modules.MPPIPlanner
  _partial_: true
  mpc: true
  iterations: 6           # the authors' fork: 5
  num_samples: 512
  num_elites: 64
  num_pi_trajs: 24
  min_std: 0.05
  max_std: 2.0
  temperature: 0.5
  plan_value: avg         # avg (official) | min (fork)
  train_noise: 1.0        # official 1; the fork 0
