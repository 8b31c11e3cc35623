# go for the goal, but wait in place while the predator is visible and closer than `danger` (arena units; the
# signature's default 0.3)
_target_: cellworld.policies.cautious_policy
