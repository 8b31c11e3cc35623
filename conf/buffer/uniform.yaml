# Uniform windows (TD-MPC2's default replay).
kind: uniform
options:
  weighting: window       # every valid window equally likely (episode: episode first, then a crop)
