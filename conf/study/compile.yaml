# The torch.compile learning-curve check (agent.compile, losses/compiled_tdmpc2.py): eager against the update's loss
# compiled whole, on the same seeds at the CPU preset. Compiled updates differ from eager at rounding level, which
# compounds over a run, so a preset may turn agent.compile on only once this study shows goal-rate and success
# curves that agree within their intervals (docs/BENCHMARKS.md §torch.compile):
#   python -m study.reproduce compile
title: "torch.compile against eager (learning-curve check)"
store: true
seeds: [0, 1, 2, 3, 4]
conditions:
  eager: [experiment=tdmpc2, agent.compile=false]
  compiled: [experiment=tdmpc2, agent.compile=true]
contrasts:
  - [compiled, eager]
# the runs predate summary.json's hardware record: what their commit notes say (b5a9569: "eager seeds 0-2 and
# compiled 0-1 on a Zen 1, the rest on a Zen 3"; 2c038f8: that Zen 3 is family 25 model 1, AVX2)
hardware_not_recorded:
  eager:
    0: "commit b5a9569: a 2-core AMD EPYC Zen 1"
    1: "commit b5a9569: a 2-core AMD EPYC Zen 1"
    2: "commit b5a9569: a 2-core AMD EPYC Zen 1"
    3: "commit 2c038f8: a 2-core AMD EPYC Zen 3 (family 25 model 1, AVX2)"
    4: "commit b5a9569: a 2-core AMD EPYC Zen 3"
  compiled:
    0: "commit b5a9569: a 2-core AMD EPYC Zen 1"
    1: "commit b5a9569: a 2-core AMD EPYC Zen 1"
    2: "commit b5a9569: a 2-core AMD EPYC Zen 3"
    3: "commit b5a9569: a 2-core AMD EPYC Zen 3"
    4: "commit b5a9569: a 2-core AMD EPYC Zen 3"
