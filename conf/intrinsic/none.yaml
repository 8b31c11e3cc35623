# No intrinsic reward: the task reward only.
_target_: training.intrinsic.NoIntrinsic
