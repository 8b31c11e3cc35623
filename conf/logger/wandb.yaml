# CSV plus wandb, offline by default (WANDB_MODE=offline; upload later with `wandb sync`).
wandb:
  mode: offline
  project: micebench
  name: ${experiment_name}-seed${seed}
  group: ${experiment_name}
