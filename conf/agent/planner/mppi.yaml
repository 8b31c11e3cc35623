# TD-MPC2's MPPI planner, the official 512 x 6: options and official defaults are the signature of
# modules.MPPIPlanner (iterations 6, the fork 5; plan_value avg | min (fork); train_noise 1, the fork 0; ...).
# Called with the world model (_partial_).
_target_: modules.MPPIPlanner
_partial_: true
