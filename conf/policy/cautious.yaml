# go for the goal, but wait in place while the predator is visible and closer than `danger` (arena units)
_target_: cellworld.policies.cautious_policy
name: cautious
danger: 0.3
