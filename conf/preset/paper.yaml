# @package _global_
# The paper preset (python -m training.reproduce --preset paper --launcher slurm): 100k env steps, the authors'
# 5M-parameter model (model=paper), the official planner (agent=tdmpc2), the exact 20 x 20 VP grid, 100
# evaluation episodes every 5000 steps. The authors' released setting (experiment=vp_release) was measured earlier at ~1.2 s per env step on 2 CPU cores (~34 h a run): meant for a GPU
# (device=cuda) or a cluster.
defaults:
  - override /model: paper
  - override /agent: tdmpc2
total_steps: 100000
batch_size: 256
eval:
  every: 5000
  episodes: 100
  num_envs: 50
checkpoint:
  every: 5000
