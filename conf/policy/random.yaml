# uniform random (x, y, wait) actions: the statistics of the original's random-policy recordings
_target_: cellworld.policies.random_policy
