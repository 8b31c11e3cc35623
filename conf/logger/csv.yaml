# train.csv and eval.csv in the run directory (always written).
defaults:
  - base_logger
  - _self_
_target_: training.logger.RunLogger
