# CSV plus wandb, offline by default (WANDB_MODE=offline; upload later with `wandb sync`).
_target_: training.logger.RunLogger
wandb:
  mode: offline
  project: micebench
  name: ${experiment_name}-seed${seed}
  group: ${experiment_name}
