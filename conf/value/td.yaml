# TD-MPC2's target: r + gamma * min of two random target Q heads at a' ~ pi(z').
defaults:
  - base_td
  - _self_
_target_: losses.value_estimators.TDTarget
name: td
