# Trauma-Inspired Safety Buffer: a share of windows with a puff in every batch (replay.TISBSampler: fraction 0.5,
# the paper's text; mode pool = the authors' 5B candidate pool | anchored; fill; weighting window), negative rewards
# x200 when sampled (replay.NegativeRewardAmplifier: factor; out_key null = overwrite ("next","reward"), or e.g.
# [next, reward_amplified] with agent.loss.target_reward_key=[next, reward_amplified] to amplify the TD target only).
# Defaults: those signatures. buffer.transform=null: no amplification; buffer.sampler._target_=replay.WindowSampler:
# no rebalancing.
defaults:
  - base_tisb
  - _self_
_target_: replay.WindowReplayBuffer
batch_size: ${batch_size}
storage:
  _target_: torchrl.data.LazyTensorStorage
  max_size: ${buffer_capacity}
sampler:
  _target_: replay.TISBSampler
  slice_len: ${oc.select:agent.horizon,1}
transform:
  _target_: replay.NegativeRewardAmplifier
