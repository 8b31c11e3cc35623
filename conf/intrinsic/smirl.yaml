# SMiRL (Berseth et al. 2021) as an env transform: per-episode Gaussian over prey (x, y), bonus coef * log p(s').
# Options and defaults (dims [0, 1], coef 0.01, mode bonus | replace, std_floor, clip): training.intrinsic.SMiRL.
_target_: training.intrinsic.SMiRL
