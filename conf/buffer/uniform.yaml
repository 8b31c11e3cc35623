# Uniform windows (TD-MPC2's default replay): torchrl's ReplayBuffer(storage=, sampler=), each a nested node.
# Options and defaults: the signatures of replay.WindowReplayBuffer, torchrl's LazyTensorStorage and
# replay.WindowSampler (weighting: window = every valid window equally likely | episode = an episode, then a crop).
defaults:
  - base_uniform
  - _self_
_target_: replay.WindowReplayBuffer
batch_size: ${batch_size}                    # windows per sample
storage:
  _target_: torchrl.data.LazyTensorStorage
  max_size: ${buffer_capacity}               # rows (the run sets the device)
sampler:
  _target_: replay.WindowSampler
  slice_len: ${oc.select:agent.horizon,1}    # the agent's window: TD-MPC2's horizon, 1 transition otherwise
