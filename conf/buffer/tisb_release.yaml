# TISB as the authors shipped it (config.yaml of the release): 35 % negative windows, drawn episode first.
defaults:
  - tisb
  - _self_
sampler:
  fraction: 0.35
  weighting: episode      # the authors' release: an episode, then a crop (oversamples short episodes)
