# The authors' "5M" model (TD-MPC2 size 5): 4.94M parameters with the 10-dim observation.
defaults:
  - base_world_model
  - _self_
_target_: modules.ModelConfig
latent_dim: 512
enc_dim: 256
num_enc_layers: 2
mlp_dim: 512
num_q: 5
dropout: 0.01
simnorm_dim: 8
num_bins: 101
vmin: -10.0
vmax: 10.0
activation: mish
action_space: symmetric   # symmetric (agent in [-1,1]) | unit (the fork's [0,1] quirks)
