# CPU-sized model: latent 128 / MLP 256, 5 Q heads (1.03M parameters).
latent_dim: 128
enc_dim: 256
num_enc_layers: 2
mlp_dim: 256
num_q: 5
dropout: 0.01
simnorm_dim: 8
num_bins: 101
vmin: -10.0
vmax: 10.0
activation: mish
action_space: symmetric   # symmetric (agent in [-1,1]) | unit (the fork's [0,1] quirks)
