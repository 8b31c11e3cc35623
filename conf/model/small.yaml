# CPU-sized model: latent 128 / MLP 256, 5 Q heads (1.03M parameters), SiLU and no dropout (docs/TD_MPC2.md §CPU cost:
# Mish is ~9x slower than SiLU on the CPU build and dropout's RNG costs ~12 %; model.activation=mish model.dropout=0.01
# gives the original's choices at this size).
_target_: modules.ModelConfig
latent_dim: 128
mlp_dim: 256
dropout: 0.0
activation: silu
