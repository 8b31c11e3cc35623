# Uniform windows (TD-MPC2's default replay): replay.WindowSampler, whose signature has the options and defaults
# (weighting: window = every valid window equally likely | episode = an episode, then a crop).
_target_: replay.WindowSampler
slice_len: ${oc.select:agent.horizon,1}    # the agent's window: TD-MPC2's horizon, 1 transition otherwise
