# CSV plus wandb, offline by default (WANDB_MODE=offline; upload later with `wandb sync`).
defaults:
  - base_logger
  - _self_
_target_: training.logger.RunLogger
wandb:
  mode: offline
  project: micebench
  name: ${experiment_name}-seed${seed}
  group: ${experiment_name}
