# Proportional prioritized replay over window starts (Schaul et al. 2016): uniform replay with
# buffer/sampler=prioritized (replay.PrioritizedWindowSampler).
defaults:
  - uniform
  - override sampler: prioritized
  - _self_
