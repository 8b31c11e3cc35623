# The authors' TD-MPC2 training wrapper: always 300 steps, frozen at the goal with +1 per remaining step.
defaults:
  - botevade
  - _self_
episode_mode: fixed_length
