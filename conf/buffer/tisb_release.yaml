# TISB as the authors shipped it (config.yaml of the release): 35 % negative windows.
defaults:
  - base_tisb
  - _self_
_target_: replay.buffers.tisb_buffer
kind: tisb
amplify_targets: both     # which losses see amplified rewards: both (authors') | reward | td_target
options:
  fraction: 0.35
  mode: pool              # pool (the authors' 5B candidate pool) | anchored
  pool_factor: 5
  rebalance: true
  amplify: true
  amplification: 200.0
  amplified_key: null     # null: overwrite ("next","reward") in the sample; or e.g. [next, reward_amplified]
  weighting: episode      # the authors' release: an episode, then a crop (see buffer/tisb.yaml)
