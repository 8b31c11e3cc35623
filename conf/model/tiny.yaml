# Toy model for tests and smoke runs.
_target_: modules.ModelConfig
latent_dim: 16
enc_dim: 32
mlp_dim: 32
num_q: 2
dropout: 0.0
num_bins: 21
activation: silu
