# @package _global_
# The paper's regime on a CPU (python -m study.reproduce paper_regime --preset regime): 100k env steps and the
# paper text's hyperparameters (gamma 0.995, lr 1e-4, batch 512, 1,000 seed steps and 1,000 pretraining updates,
# horizon 3) on a model and planner that fit 2 CPU cores: model=cpu (latent 64, MLP 128, 5 Q heads) and the lite
# planner (agent=tdmpc2_lite: 128 samples, 3 iterations). Deviation from the text: 0.5 updates per env step (the
# text: 1), which halves the cost of a run. 100 evaluation episodes for the reported checkpoints (best and last).
# Why model=cpu, from the pilots (results/paper_regime/pilot*/): with it plain TD-MPC2 becomes the straight runner
# (success and median steps equal to the straight-to-goal control on the same episodes) by 10k-20k env steps;
# with the tiny model=regime it also runs straight (7-11 steps) but is puffed more (0.42-0.45 against the
# straight runner's 0.65 on the same 100 episodes).
defaults:
  - override /model: cpu
  - override /agent: tdmpc2_lite
total_steps: 100000
discount: 0.995
batch_size: 512
seed_steps: 1000
pretrain_updates: null    # = seed_steps, as the original
utd_ratio: 0.5
num_threads: 1
agent:
  lr: 1.0e-4
  horizon: 3
                          # agent.compile=true makes its updates (~85 % of a run) only 1.10x faster at model=cpu
                          # on an AVX2 Zen 3 (1.8-2.2x at the tiny model=regime on an Ice Lake; docs/BENCHMARKS.md
                          # §torch.compile), so it stays off: the learning-curve check (results/compile/, 5 seeds
                          # per arm) found no difference at alpha 0.05 but could not exclude one of 12 points
eval:
  every: 10000
  validation_episodes: 20
  episodes: 100
  num_envs: 100
checkpoint:
  every: 5000              # a kill (a job's end) loses at most 5k env steps
