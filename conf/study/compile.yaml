# The torch.compile learning-curve check (agent.compile, losses/compiled_tdmpc2.py): eager against the update's loss
# compiled whole, on the same seeds at the CPU preset. Compiled updates differ from eager at rounding level, which
# compounds over a run, so a preset may turn agent.compile on only once this study shows goal-rate and success
# curves that agree within their intervals (docs/BENCHMARKS.md §torch.compile):
#   python -m training.reproduce compile
title: "torch.compile against eager (learning-curve check)"
store: true
seeds: [0, 1, 2, 3, 4]
conditions:
  eager: [experiment=tdmpc2, agent.compile=false]
  compiled: [experiment=tdmpc2, agent.compile=true]
contrasts:
  - [compiled, eager]
