# @package _global_
# Plain TD-MPC2: uniform replay, the standard TD target.
experiment_name: tdmpc2
