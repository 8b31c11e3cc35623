# uniform random (x, y, wait) actions: the statistics of the original's random-policy recordings
defaults:
  - base_random
  - _self_
_target_: cellworld.policies.random_policy
name: random
