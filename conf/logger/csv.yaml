# train.csv and eval.csv in the run directory (always written).
wandb: null
