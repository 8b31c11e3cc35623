# The paper's TD-MPC2 surprise: r_td = r - coef * MSE(d(z_t, a_t), sg(enc(o_{t+1}))), in the TD target only.
# Options and defaults (coef 0.1, target next | current): training.intrinsic.LatentSurprise.
_target_: training.intrinsic.LatentSurprise
