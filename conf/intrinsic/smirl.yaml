# SMiRL (Berseth et al. 2021) as an env transform: per-episode Gaussian over prey (x, y), bonus coef * log p(s').
defaults:
  - base_smirl
  - _self_
_target_: training.intrinsic.SMiRL
name: smirl
dims: [0, 1]
coef: 0.01
mode: bonus
std_floor: 0.01
clip: 300.0
