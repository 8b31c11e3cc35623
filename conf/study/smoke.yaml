# A seconds-long study for tests and a first try: python -m study.reproduce smoke debug=tiny
title: "Smoke study: TD-MPC2 vs TISB"
scratch: true   # a try, not a result: the report goes to the sweep directory (outputs/), not results/
seeds: [0, 1]
conditions:
  tdmpc2: [experiment=tdmpc2]
  tisb: [experiment=tisb]
  tdmpc2_again: {overrides: [experiment=tdmpc2], seeds: [2, 3]}   # negative control: other seeds
contrasts:
  - [tisb, tdmpc2]
negative_control: [tdmpc2_again, tdmpc2]
