# never move: the wait action at every step (a control for the behaviour metrics)
_target_: cellworld.policies.still_policy
