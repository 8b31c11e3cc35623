# Trauma-Inspired Safety Buffer: TISB's sampler (buffer/sampler=tisb: a share of windows with a puff in every batch)
# and the amplifier of negative rewards when sampled (buffer/transform=amplify). buffer/transform=null: no
# amplification; buffer/sampler=window (or buffer.sampler._target_=replay.WindowSampler, the class alone: TISB's
# options it does not take are dropped): no rebalancing.
defaults:
  - uniform
  - transform: amplify
  - override sampler: tisb
  - _self_
