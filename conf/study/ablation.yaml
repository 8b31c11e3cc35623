# The paper's ablation: plain TD-MPC2 against each mechanism and VP-TD-MPC2 (variance penalty + TISB).
# conditions: name -> the overrides that define its runs (the seed is added per run). Runs whose overrides
# coincide with another study's are shared (they run once).
title: "Ablation: TD-MPC2, PER, TISB, SMiRL and VP-TD-MPC2"
seeds: [0, 1, 2]
conditions:
  tdmpc2: [experiment=tdmpc2]
  per: [experiment=per]
  tisb: [experiment=tisb]
  smirl_latent: [experiment=smirl_latent]   # the paper's SMiRL: latent prediction error in the TD target
  smirl: [experiment=smirl]                 # the SMiRL paper's density bonus
  vp_tdmpc2: [experiment=vp_tdmpc2]
  # the negative control: the baseline again on other seeds; its difference from tdmpc2 must not be significant
  tdmpc2_seeds345: {overrides: [experiment=tdmpc2], seeds: [3, 4, 5]}
# [a, b]: a - b with its interval and exact test; the paper's claims about them are analysis.study.CLAIMS
contrasts:
  - [vp_tdmpc2, tdmpc2]
  - [tisb, tdmpc2]
  - [per, tdmpc2]
  - [smirl_latent, tdmpc2]
  - [smirl, tdmpc2]
negative_control: [tdmpc2_seeds345, tdmpc2]
