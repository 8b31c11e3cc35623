# The CPU preset's model (results/ on a 2-core machine): latent 64 / MLP 128, 5 Q heads (the ensemble the VP
# penalty needs), SiLU, no dropout. About 4x cheaper per update than model=small.
defaults:
  - base_world_model
  - _self_
_target_: modules.ModelConfig
latent_dim: 64
enc_dim: 128
num_enc_layers: 2
mlp_dim: 128
num_q: 5
dropout: 0.0
simnorm_dim: 8
num_bins: 101
vmin: -10.0
vmax: 10.0
activation: silu
action_space: symmetric
