# go for the goal, but wait in place while the predator is visible and closer than `danger` (arena units)
name: cautious
danger: 0.3
