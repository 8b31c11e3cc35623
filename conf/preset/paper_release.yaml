# @package _global_
# The paper preset with the released code's values instead of the text's (docs/PAPER.md §Paper text and released
# code): γ from TD-MPC2's heuristic (0.9833), lr 3e-4, the deterministic 20 x 20 VP grid. Everything else as
# preset=paper.
defaults:
  - paper
  - _self_
discount: null
agent:
  lr: 3.0e-4
