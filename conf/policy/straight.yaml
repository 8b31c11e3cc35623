# always request the goal cell: the reckless direct path (6 steps to the goal without a predator)
_target_: cellworld.policies.straight_policy
