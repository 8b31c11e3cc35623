# The bf16 learning-curve check (agent.precision): fp32 against bf16 autocast on the same seeds. agent.precision=auto
# becomes the default only once this study, run on a CPU with bf16 matrix units (AVX-512-BF16 or AMX) or a GPU,
# shows goal-rate and success curves that agree within their intervals. On a CPU without those units bf16 is
# emulated and far slower (benchmarks/precision_speed.py), so the check is left to such hardware:
#   python -m study.reproduce precision
title: "bf16 autocast against fp32 (learning-curve check)"
seeds: [0, 1, 2]
conditions:
  fp32: [experiment=tdmpc2, agent.precision=fp32]
  bf16: [experiment=tdmpc2, agent.precision=bf16]
contrasts:
  - [bf16, fp32]
