# The tiny widths (latent 16, MLP 32, 21 bins) with the paper's 5 Q heads (ModelConfig's default num_q: the
# ensemble the variance penalty and the official TD target use): at batch 512 an update costs about 1/3 of
# model=cpu's and a plan of 8 envs about 0.4x (Intel Xeon Ice Lake, 1 thread: update 34 ms vs 89 ms, plan 20 ms vs
# 52 ms). The first paper_regime pilot used it (results/paper_regime/pilot/): plain TD-MPC2 ran straight to the goal
# but was puffed more often than the straight-to-goal control, so preset=regime now uses model=cpu.
_target_: modules.ModelConfig
latent_dim: 16
enc_dim: 32
mlp_dim: 32
dropout: 0.0
num_bins: 21
activation: silu
