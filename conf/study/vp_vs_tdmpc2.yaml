# The paper's central contrast on the CPU preset, re-run with every evaluation's trajectories kept, so that the
# yardstick's set overlaps, filtered lengths and per-episode exploration are computed for trained agents (the
# earlier studies' runs kept per-seed summaries only). Its runs are the ablation's tdmpc2 and vp_tdmpc2 runs.
title: "VP-TD-MPC2 against TD-MPC2 on the paper's yardstick"
seeds: [0, 1, 2]
conditions:
  tdmpc2: [experiment=tdmpc2]
  vp_tdmpc2: [experiment=vp_tdmpc2]
contrasts:
  - [vp_tdmpc2, tdmpc2]
