# Toy model for tests and smoke runs.
defaults:
  - base_world_model
  - _self_
_target_: modules.ModelConfig
latent_dim: 16
enc_dim: 32
num_enc_layers: 2
mlp_dim: 32
num_q: 2
dropout: 0.0
simnorm_dim: 8
num_bins: 21
vmin: -10.0
vmax: 10.0
activation: silu
action_space: symmetric
