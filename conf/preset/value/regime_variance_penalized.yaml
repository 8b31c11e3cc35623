# preset=regime with the variance-penalised target: the 4 x 4 VP grid. Measured at model=regime (the preset's model
# then; model=cpu now, not yet measured): an update costs 89 ms of CPU against 1.30 s with the authors' 20 x 20 grid
# and 1.32 s with 400 sampled actions (plain TD-MPC2: 34 ms; benchmarks/vp_update_cost.py, Intel Xeon Ice Lake @
# 2.60 GHz, 1 thread, load 3-5 on 2 cores): 50k updates take ~1.2 h with it and ~18 h with 400 actions.
grid_size: 4
