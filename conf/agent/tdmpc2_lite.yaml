# TD-MPC2 with a CPU planning budget: the lite planner (agent/planner=lite, docs/TD_MPC2.md §CPU cost). Everything
# else as tdmpc2.
defaults:
  - tdmpc2
  - override planner: lite
  - _self_
