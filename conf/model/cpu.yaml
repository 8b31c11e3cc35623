# The CPU preset's model (results/ on a 2-core machine): latent 64 / MLP 128, 5 Q heads (the ensemble the VP
# penalty needs), SiLU, no dropout. About 4x cheaper per update than model=small.
_target_: modules.ModelConfig
latent_dim: 64
enc_dim: 128
mlp_dim: 128
dropout: 0.0
activation: silu
