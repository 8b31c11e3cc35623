# @package _global_
# The CPU preset of the paper's comparison (python -m study.reproduce --preset cpu): every run fits in a few
# minutes of one core on a 2-core laptop (measured per study in results/<study>/README.md). Smaller model
# (model=cpu), 10k env steps instead of 100k, a 10-episode validation pass every 2500 steps,
# 30 episodes for the reported evaluation (last and best checkpoint). The VP grid is 4 x 4 here
# (conf/preset/value/cpu_variance_penalized.yaml, for variance-penalised conditions); its fidelity to the exact
# 20 x 20 grid is measured in results/ablation/README.md.
defaults:
  - override /model: cpu
total_steps: 10000
batch_size: 64
num_threads: 1
eval:
  every: 2500
  validation_episodes: 10
  episodes: 30
  num_envs: 30
checkpoint:
  every: 2500
