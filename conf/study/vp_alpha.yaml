# The variance penalty's weight alpha (paper: higher is overly cautious, lower risk-prone).
title: "VP-TD-MPC2 penalty weight alpha"
seeds: [0, 1, 2]
conditions:
  a0.05: [experiment=vp_tdmpc2, value.alpha=0.05]
  a0.1: [experiment=vp_tdmpc2, value.alpha=0.1]
  a0.2: [experiment=vp_tdmpc2]              # the default (0.2): the ablation's vp_tdmpc2 runs
  a0.4: [experiment=vp_tdmpc2, value.alpha=0.4]
# (a negative control: `name: {overrides: [...], seeds: [...]}` plus `negative_control: [name, baseline]`,
# as in ablation.yaml)
contrasts:
  - [a0.4, a0.2]
  - [a0.2, a0.05]
