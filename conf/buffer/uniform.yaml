# Uniform windows (TD-MPC2's default replay): torchrl's ReplayBuffer(storage=, sampler=), each a nested node; the
# sampler is its own group (buffer/sampler=window | prioritized | tisb). Options and defaults: the signatures of
# replay.WindowReplayBuffer and torchrl's LazyTensorStorage.
defaults:
  - sampler: window
  - _self_
_target_: replay.WindowReplayBuffer
batch_size: ${batch_size}                    # windows per sample
storage:
  _target_: torchrl.data.LazyTensorStorage
  max_size: ${buffer_capacity}               # rows (the run sets the device)
