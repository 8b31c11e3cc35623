experiment_name: tdmpc2
seed: 12
resume: true
device: cpu
num_threads: 1
members: 1
num_envs: 8
total_steps: 100000
seed_steps: 1000
pretrain_updates: null
utd_ratio: 0.5
batch_size: 512
buffer_capacity: 100000
segment_len: 100
discount: 0.995
log_every: 500
time_limit_s: null
progress: false
plugins: []
eval:
  every: 10000
  episodes: 100
  validation_episodes: 20
  validation_seed: 54321
  num_envs: 100
  mpc: true
  seed: 12345
checkpoint:
  every: 5000
env:
  _target_: cellworld.BotEvadeEnv
  world: '21_05'
  predator: true
  substeps: 11
  speed_law: original
  snapping: lookup
  visibility: exact
  predator_wander: uniform
  capture_radius: 0.1
  capture_requires_visibility: true
  capture_ends_episode: false
  cooldown_s: 0.5
  carry_cooldown_across_reset: false
  carry_controls_across_reset: false
  goal_radius: 0.1
  max_steps: 300
  episode_mode: fixed_length
  fov_deg: 360.0
  collisions: none
  observation: paper10
  action: continuous
  wait_action: true
  wait_jitter: 0.02
  reward_puff: -1.0
  reward_goal: 1.0
  prey_speed: 0.5
  prey_turn_speed: 20.0
  predator_speed_ratio: 0.15
  predator_turn_ratio: 0.175
  rng: counter
  invalid_action: raise
  backend: auto
agent:
  _target_: training.agents.tdmpc2.TDMPC2Agent
  horizon: 3
  lr: 0.0001
  enc_lr_scale: 0.3
  grad_clip_norm: 20.0
  tau: 0.01
  train_mpc: true
  loss:
    _target_: losses.TDMPC2Loss
    _partial_: true
    rho: 0.5
    consistency_coef: 20.0
    reward_coef: 0.1
    value_coef: 0.1
    entropy_coef: 0.0001
    policy_q: avg
    policy_loss: official
    scale_tau: 0.01
    reward_key:
    - next
    - reward
    target_reward_key:
    - next
    - reward
  planner:
    _target_: modules.MPPIPlanner
    _partial_: true
    iterations: 3
    num_samples: 128
    num_elites: 16
    num_pi_trajs: 8
    min_std: 0.05
    max_std: 2.0
    temperature: 0.5
    plan_value: avg
    train_noise: 1.0
    mpc: true
    observation_key: observation
    action_key: action
    is_init_key: is_init
    active_key: active
  precision: fp32
  compile: false
model:
  _target_: modules.ModelConfig
  latent_dim: 64
  enc_dim: 128
  num_enc_layers: 2
  mlp_dim: 128
  num_q: 5
  dropout: 0.0
  simnorm_dim: 8
  num_bins: 101
  vmin: -10.0
  vmax: 10.0
  activation: silu
  log_std_min: -10.0
  log_std_max: 2.0
  action_space: symmetric
buffer:
  _target_: replay.WindowReplayBuffer
  storage:
    _target_: torchrl.data.LazyTensorStorage
    max_size: 100000
    device: cpu
    ndim: 1
    compilable: false
    consolidated: false
    shared_init: false
    cleanup_memmap: true
  sampler:
    _target_: replay.WindowSampler
    slice_len: 3
    episode_key: episode
    done_key:
    - next
    - done
    weighting: window
    seed: null
  batch_size: 512
  transform: null
value: {}
intrinsic:
  _target_: training.intrinsic.NoIntrinsic
logger:
  _target_: training.logger.RunLogger
  wandb: null
data: null
preset: null
experiment: null
debug: null
