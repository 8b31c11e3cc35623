# TISB's amplification of negative rewards (paper: 200 chosen; smaller changed little, larger slowed training).
title: "TISB amplification factor"
seeds: [0, 1, 2]
conditions:
  x1: [experiment=tisb, buffer.transform.factor=1.0]
  x20: [experiment=tisb, buffer.transform.factor=20.0]
  x200: [experiment=tisb]                   # the default (200): the ablation's tisb runs
  x1000: [experiment=tisb, buffer.transform.factor=1000.0]
# (a negative control: `name: {overrides: [...], seeds: [...]}` plus `negative_control: [name, baseline]`,
# as in ablation.yaml)
contrasts:
  - [x200, x1]
  - [x200, x20]
  - [x1000, x200]
