# The paper-regime study's model (conf/preset/regime.yaml): the tiny widths (latent 16, MLP 32, 21 bins) with the
# paper's 5 Q heads (ModelConfig's default num_q: the ensemble the variance penalty and the official TD target
# use). Chosen to fit 100k env steps x >= 10 seeds x 5 arms on 2 CPU cores: at batch 512 an update costs about 1/3 of model=cpu's and a plan of
# 8 envs about 0.4x (Intel Xeon Ice Lake, 1 thread: update 34 ms vs 89 ms, plan 20 ms vs 52 ms). Whether plain
# TD-MPC2 reaches the paper's regime at this size is what the study's pilot measures (results/paper_regime/).
defaults:
  - base_world_model
  - _self_
_target_: modules.ModelConfig
latent_dim: 16
enc_dim: 32
mlp_dim: 32
dropout: 0.0
num_bins: 21
activation: silu
