
defaults:
  - base_none
  - _self_
_target_: training.intrinsic.NoIntrinsic
