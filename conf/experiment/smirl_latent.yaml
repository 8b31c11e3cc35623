# @package _global_
# The paper's TD-MPC2 surprise variant: latent prediction error as a penalty in the TD target.
defaults:
  - override /intrinsic: smirl_latent
experiment_name: smirl_latent
