# always request the goal cell: the reckless direct path (6 steps to the goal without a predator)
name: straight
