# The paper's TD-MPC2 surprise: r_td = r - coef * MSE(d(z_t, a_t), sg(enc(o_{t+1}))), in the TD target only.
defaults:
  - base_smirl_latent
  - _self_
_target_: training.intrinsic.LatentSurprise
name: smirl_latent
coef: 0.1
target: next              # next (default) | current (the quantity the authors logged)
