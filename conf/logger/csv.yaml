# train.csv and eval.csv in the run directory (always written).
_target_: training.logger.RunLogger
