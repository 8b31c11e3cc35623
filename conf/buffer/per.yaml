# Proportional prioritized replay over window starts (Schaul et al. 2016; pure PyTorch).
defaults:
  - base_per
  - _self_
_target_: replay.buffers.per_buffer
kind: per
options:
  alpha: 0.6
  beta: 0.4
  beta_end: 1.0
  beta_steps: null        # null: the run's number of updates (β reaches beta_end at the last update)
  eps: 1.0e-6
