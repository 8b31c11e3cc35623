# TISB's negative fraction f: the share of each batch drawn from windows with a puff (paper: best at 50 %).
title: "TISB negative fraction"
seeds: [0, 1, 2]
conditions:
  f0.00: [experiment=tisb, buffer.sampler.fraction=0.0]
  f0.25: [experiment=tisb, buffer.sampler.fraction=0.25]
  f0.50: [experiment=tisb]                  # the default (0.5): the ablation's tisb runs
  f0.75: [experiment=tisb, buffer.sampler.fraction=0.75]
  f1.00: [experiment=tisb, buffer.sampler.fraction=1.0]
# (a negative control: `name: {overrides: [...], seeds: [...]}` plus `negative_control: [name, baseline]`,
# as in ablation.yaml)
contrasts:
  - [f0.50, f0.00]
  - [f0.50, f0.25]
  - [f0.50, f0.75]
  - [f0.50, f1.00]
