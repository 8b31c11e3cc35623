# Uniform windows (TD-MPC2's default replay).
defaults:
  - base_uniform
  - _self_
_target_: replay.buffers.uniform_buffer
kind: uniform
options:
  weighting: window       # every valid window equally likely (episode: episode first, then a crop)
