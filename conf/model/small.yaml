# CPU-sized model: latent 128 / MLP 256, 5 Q heads (1.03M parameters), SiLU and no dropout (docs/TD_MPC2.md §CPU cost:
# Mish is ~9x slower than SiLU on the CPU build and dropout's RNG costs ~12 %; model.activation=mish model.dropout=0.01
# gives the original's choices at this size).
defaults:
  - base_world_model
  - _self_
_target_: modules.ModelConfig
latent_dim: 128
enc_dim: 256
num_enc_layers: 2
mlp_dim: 256
num_q: 5
dropout: 0.0
simnorm_dim: 8
num_bins: 101
vmin: -10.0
vmax: 10.0
activation: silu
action_space: symmetric   # symmetric (agent in [-1,1]) | unit (the fork's [0,1] quirks)
