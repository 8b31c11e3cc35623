# Trauma-Inspired Safety Buffer: a share of windows with a puff in every batch, negative rewards x200 when sampled.
defaults:
  - base_tisb
  - _self_
_target_: replay.buffers.tisb_buffer
kind: tisb
amplify_targets: both     # which losses see amplified rewards: both (authors') | reward | td_target
                          # (reward / td_target need options.amplified_key, so the raw reward survives)
options:
  fraction: 0.5           # the paper's text; the authors' shipped config: 0.35 (buffer=tisb_release)
  mode: pool              # pool (the authors' 5B candidate pool) | anchored
  pool_factor: 5
  rebalance: true
  amplify: true
  amplification: 200.0
  amplified_key: null     # null: overwrite ("next","reward") in the sample; or e.g. [next, reward_amplified]
  weighting: window       # the unit TISB draws: every valid window of agent.horizon transitions equally likely
                          # (one transition for the model-free agents), like buffer=uniform; episode = an episode,
                          # then a crop (the authors' release; oversamples short episodes)
