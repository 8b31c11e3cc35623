# @package _global_
# The paper preset (python -m study.reproduce --preset paper --launcher slurm): the values the paper's text
# states (docs/PAPER.md §Paper text and released code), 100k env steps, the authors' 5M-parameter model (model=paper:
# 5 Q networks), the official planner (agent=tdmpc2, horizon 3), 100 evaluation episodes per evaluation. For
# variance-penalised conditions conf/preset/value/paper_variance_penalized.yaml sets value.actions=sample (400
# uniformly sampled actions, the text's wording; value.grid_size=20 is the default). The released code's values:
# preset=paper_release.
# Meant for a GPU (device=cuda) or a cluster: ~1.2 s per env step on 2 CPU cores was measured for the release.
defaults:
  - override /model: paper
  - override /agent: tdmpc2
total_steps: 100000
discount: 0.995           # the text's γ (the release: TD-MPC2's heuristic, 0.9833 for 300-step episodes)
batch_size: 512
seed_steps: 1000
pretrain_updates: null    # = seed_steps, as the original
utd_ratio: 1.0
agent:
  lr: 1.0e-4              # the text's (the release: 3e-4)
  horizon: 3
eval:
  every: 5000
  validation_episodes: 20 # per validation pass (the learning curve and the best-checkpoint selection)
  episodes: 100           # per seed; the best and the last checkpoint are both evaluated on them
  num_envs: 50
checkpoint:
  every: 5000
